"""Identification from a measured log: a weighted least-squares output-error fit on the
step QP's graph, and the reactions the robot carried along the fitted motion.

The way through::

    >>> from gaussopt import load_problem
    >>> from gaussopt.estimation import identify
    >>> result = identify(load_problem("identify_demo"))          # the log it names
    >>> result.parameters["robot.motors.constant"]["value"]       # doctest: +SKIP

The model is driven by the logged voltages (zero-order hold by default, or linear between
the rows); the unknowns are the parameters named in the ``identify`` section and, with
``initial_state: free``, the initial state. The fit minimises

    1/2 sum_j sum_c ((y_c(t_j) - Y_c,j) / sigma_c)^2

over the log's rows j and measured columns c (sigma_c from ``identify.noise``), subject
to the dynamics, transcribed by collocation on the log's time grid
(:class:`gaussopt.estimation.fit.FitTranscription`: the same reduced dynamics as
``optimize``, the step QP's closed-form KKT solve with p partly symbolic), and solved by
IPOPT with exact derivatives.

Standard errors and identifiability: :mod:`gaussopt.estimation.covariance`.

Rolling friction. The fit uses the smooth friction sign tanh(phi'/eps) of ``optimize``
(no stick): a wheel that the log shows held still for a while is modelled as creeping at
|phi'| < eps instead. The replay of the fitted parameters in the exact simulator (stick
and breakaway) measures what that costs (``replay_max_deviation_m``), and the README
gives the bias it puts on delta.

Reactions along the fit: the step QP's multipliers (:attr:`gaussopt.model.Model.report_row`)
at the fitted states, with the fitted parameters and the logged voltages, through the
same :func:`gaussopt.simulation.reactions.reaction_columns` as ``simulate``.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..model.graph import NPOWER, Model
from ..model.state import full_state, wheel_rates
from ..optimal.dynamics import STATE_NAMES
from ..optimal.schemes import make_scheme
from ..optimal.progress import IpoptProgress
from ..problem.files import load_problem
from ..problem.robot import PARAM_NAMES, Robot, robot_value, robot_with
from ..problem.specs import IDENTIFIABLE, InitialState, Problem
from ..runtime.memory import memory_available
from ..simulation.reactions import reaction_columns
from ..simulation.result import SimulationResult
from ..model.cache import get_model
from ..simulation.simulator import Simulator
from .bootstrap import residual_bootstrap
from .sizes import MEMORY_SHARE, SIM_ROW_BYTES, TIME_PER_INTERVAL_S, memory_estimate
from .covariance import covariance, identifiability, poorly_determined
from .isolate import SharedIterate, solve_in_child
from .fit import FIT_OUTPUTS, WHEEL_ANGLES, FitScaling, FitTranscription, build_parametric_dynamics
from .log import MeasuredLog, check_sizes, read_log
from .result import PARAMETER_UNITS, IdentifyResult

DEFAULT_IPOPT: dict[str, Any] = {
    "linear_solver": "mumps",
    "mumps_permuting_scaling": 0,
    "mumps_pivot_order": 6,
    "mumps_mem_percent": 50,
    "mu_strategy": "adaptive",
    "nlp_scaling_method": "none",
    "acceptable_tol": 1e-6,
    "print_level": 0,
    "sb": "yes",
}
"""IPOPT options of the fit (``tol`` and ``max_iter`` come from the ``identify`` section).
As for ``optimize`` (:data:`gaussopt.optimal.optimizer.DEFAULT_IPOPT`), but with MUMPS's
QAMD ordering (``mumps_pivot_order 6``, which detects quasi-dense rows): measured on the
12 s and 60 s logs of ``scripts/bench_identify.py``, it factorises the fit's KKT systems
in less time than AMF (2) or the automatic choice. ``mumps_mem_percent 50`` (IPOPT's
default is 1000): MUMPS reserves half again its estimated workspace instead of eleven
times it; on a 30 s log the process's peak virtual memory falls from 1.39 to 0.77 GB,
with the same resident memory, iterations and time (IPOPT enlarges the workspace if a
factorisation needs more)."""

RESOLUTION_PER_TAU = 3.0
"""Without ``identify.max_step``, the collocation intervals are at most this many
electrical time constants L/R of the guessed robot (its fastest): a log interval longer
than that is split. Measured on 200 Hz-100 Hz logs: one interval of 10 ms per row against
L/R = 5 ms fits without bias; at 50 Hz (20 ms rows) R, L and mu_b were off by 2-3 std
with one interval per row."""
START_SEED = 0
"""Seed of the spread starts (:meth:`Identifier.spread_starts`)."""
START_SPREAD = 3.0
"""The spread starts draw each parameter from its guess times a factor log-uniform in
[1 / START_SPREAD, START_SPREAD]."""
DISAGREE_COST = 1.0
"""Two starts that converge disagree when their costs 1/2 |r|^2 (chi-square units) differ
by more than this: they ended in different minima."""
ISOLATED_MEMORY_FACTOR = 4.0
ISOLATED_MEMORY_MIN = 2e9
"""A solve in a child process (``isolate``) may grow its address space by the larger of
ISOLATED_MEMORY_FACTOR times the fit's memory estimate and ISOLATED_MEMORY_MIN [bytes]."""
DOWN_WEIGHT = 0.5
"""With a robust loss, a sample whose weight rho'(r) / r falls below this is reported as
down-weighted."""
REPLAY_DT = 1e-3
"""Time step [s] of the exact simulator in the replay and the first guess (shorter if the
log's rows are closer)."""


class IdentifyError(ValueError):
    """The fit cannot be set up from this problem and log (bad input: one line naming the
    file and what is wrong)."""


# ---- the grid ------------------------------------------------------------------------


def resolution(max_step: float | None, robot: Robot) -> tuple[float, str]:
    """(the longest collocation interval [s], where it comes from): ``identify.max_step``
    if given, else :data:`RESOLUTION_PER_TAU` times the robot's L/R."""
    if max_step is not None:
        return float(max_step), "identify.max_step"
    return RESOLUTION_PER_TAU * robot.electrical_time_constant, f"{RESOLUTION_PER_TAU:g} L/R of the guessed robot"



def _grid(log: MeasuredLog, max_step: float | None):
    """The collocation grid: node times (N + 1,) on the log's clock, the node of each log
    row (rows,), and the voltages at the start and end of each interval (2, N) each."""
    t = log.t
    dt = np.diff(t)
    parts = np.ones(dt.size, dtype=int) if max_step is None else np.maximum(1, np.ceil(dt / max_step - 1e-9).astype(int))
    nodes = [t[:1]]
    for k in range(dt.size):
        m = parts[k]
        nodes.append(t[k] + dt[k] * np.arange(1, m + 1) / m)
    tn = np.concatenate(nodes)
    tn[np.concatenate([[0], np.cumsum(parts)])] = t  # the rows exactly
    row_node = np.concatenate([[0], np.cumsum(parts)])
    if log.hold == "linear":
        U = log.voltages_at(tn)
        Ua, Ub = U[:-1].T, U[1:].T
    else:
        k_of = np.repeat(np.arange(dt.size), parts)
        Ua = log.U[k_of].T
        Ub = Ua.copy()
    return tn, row_node, np.ascontiguousarray(Ua), np.ascontiguousarray(Ub)


# ---- the parameters --------------------------------------------------------------------


class _Progress(IpoptProgress):
    """The IPOPT iteration callback of the fit: a progress line per iteration (if asked
    for) and a stop when ``should_stop()`` says so (IPOPT then ends with
    User_Requested_Stop)."""

    def __init__(self, nx, ng, np_, write, should_stop):
        IpoptProgress.__init__(self, nx, ng, np_, write or (lambda line: None))
        self.quiet = write is None
        self.should_stop = should_stop
        self.sink = None
        """A :class:`gaussopt.estimation.isolate.SharedIterate` that gets every iterate."""

    def eval(self, arg):
        if self.sink is not None:
            self.sink.put(np.array(arg[0]).ravel())  # x: the first of nlpsol's outputs
        if self.quiet:
            self.k += 1
        else:
            IpoptProgress.eval(self, arg)
        return [1 if (self.should_stop is not None and self.should_stop()) else 0]


# ---- the fit -------------------------------------------------------------------------------


class Identifier:
    """Build once for a problem (with an ``identify`` section) and a log, then :meth:`solve`.

    Parameters
    ----------
    problem : Problem
        The robot with its known values and the initial guesses of the unknowns, and the
        ``identify`` section.
    log : MeasuredLog, or a path
        The measured log; a path is read with :func:`gaussopt.estimation.log.read_log`.
    model : Model, optional
        Reuse a built model (flat road, no payload).
    overrides : dict, optional
        Fields of :class:`gaussopt.problem.specs.IdentifySpec` to replace.
    ipopt : dict, optional
        IPOPT options on top of :data:`DEFAULT_IPOPT`.
    progress : callable, optional
        Called with one line of text per IPOPT iteration.
    should_stop : callable, optional
        Polled at every IPOPT iteration; True stops the solve (the result is then
        ``interrupted`` and keeps the last iterate).
    isolate : bool
        Run each IPOPT solve in a forked child process
        (:mod:`gaussopt.estimation.isolate`): a stop takes effect within a second, even
        inside a factorisation, and the solve's memory is bounded.

    Raises
    ------
    IdentifyError
        The problem has no ``identify`` section, the log has fewer usable samples than
        unknowns, or the fit would need more memory than there is.
    """

    def __init__(self, problem: Problem, log: MeasuredLog | str | os.PathLike, *, model: Model | None = None,
                 overrides: dict | None = None, ipopt: dict | None = None,
                 progress: Callable[[str], None] | None = None, should_stop: Callable[[], bool] | None = None,
                 isolate: bool = False):
        t0 = time.perf_counter()
        self.isolate = bool(isolate) and hasattr(os, "fork")
        spec = problem.identify
        if spec is None:
            raise IdentifyError(f"{problem.source}: identify: missing required key (`identify` needs an identify section)")
        if overrides:
            spec = replace(spec, **overrides)
        self.problem, self.spec = problem, spec
        if not isinstance(log, MeasuredLog):
            log = read_log(log, spec.measured, spec.voltage_hold)
        elif log.hold != spec.voltage_hold:
            log = replace(log, hold=spec.voltage_hold)
        lacking = [c for c in spec.measured if c not in log.columns]
        if lacking:
            raise IdentifyError(f"{log.source}: column {lacking[0]!r}: missing (identify.measured lists it)")
        check_sizes(log.source, {"U1": log.U[:, 0], "U2": log.U[:, 1], **log.columns}, log.t)
        self.log = log
        self.max_step, self.max_step_from = resolution(spec.max_step, problem.robot)
        self._check_size(spec)
        self.model = model if model is not None else get_model()
        self.keys = spec.parameters
        self.indices = tuple(PARAM_NAMES.index(IDENTIFIABLE[k]) for k in self.keys)
        self.initial_values = np.array([robot_value(problem.robot, k) for k in self.keys])
        self.scheme = make_scheme(spec.scheme, spec.degree)
        self.t_nodes, self.row_node, self.Ua, self.Ub = _grid(log, self.max_step)
        N = self.t_nodes.size - 1
        self.N = N
        wheel_angles = any(c in WHEEL_ANGLES for c in spec.measured)
        nz = 9 if wheel_angles else 7
        self.state_names = tuple(STATE_NAMES) + (WHEEL_ANGLES if wheel_angles else ())
        self.free0 = self._free_initial_states(nz)
        self._fill_measurements()
        n_est = len(self.free0) + len(self.keys)
        if self.n_obs <= n_est:
            raise IdentifyError(
                f"{log.source}: expected more measured samples than unknowns ({n_est}: {len(self.keys)} "
                f"parameters and {len(self.free0)} initial states), got {self.n_obs}")
        # scaling: the path's extent, order-one speeds, currents by their size, parameters by their guesses
        sc_z = np.ones(nz)
        for k, name in enumerate(("x", "y")):
            if name in log.columns and np.isfinite(log.columns[name]).any():
                sc_z[k] = max(1.0, float(np.nanmax(np.abs(log.columns[name]))))
        for k, name in ((5, "i1"), (6, "i2"), (7, "phi1"), (8, "phi2")):
            col = log.columns.get(name)
            if k < nz and col is not None and np.isfinite(col).any():
                sc_z[k] = max(1.0, float(np.nanmax(np.abs(col))))
        self.scaling = FitScaling(z=sc_z, theta=np.abs(self.initial_values),
                                  tau_e=problem.robot.electrical_time_constant)
        self.dyn = build_parametric_dynamics(self.model, problem.robot, self.indices, wheel_angles=wheel_angles)
        measured_idx = [FIT_OUTPUTS.index(c) for c in spec.measured]
        self.tr = FitTranscription(self.dyn, self.scheme, N, free0=self.free0, measured=measured_idx,
                                   scaling=self.scaling, loss=(spec.loss, spec.loss_scale))
        opts = dict(DEFAULT_IPOPT)
        opts.update({"tol": spec.tolerance, "max_iter": spec.max_iterations})
        opts.update(ipopt or {})
        self.ipopt_options = opts
        lay = self.tr.layout
        self._progress = _Progress(lay.nw, self.tr.ng, self.tr.npar, progress, should_stop)
        self.solver = self.tr.solver({"ipopt": opts, "print_time": False, "error_on_fail": False,
                                      "iteration_callback": self._progress})
        self.setup_time_s = time.perf_counter() - t0
        self._qp = None

    def _check_size(self, spec) -> None:
        """Refuse a fit whose memory estimate (:func:`memory_estimate`, with the rows of the
        guess's and the replay's simulation) exceeds :data:`MEMORY_SHARE` of what is
        available, from the log's times alone: before any array is sized by them."""
        log = self.log
        N = float(np.sum(np.ceil(np.diff(log.t) / self.max_step - 1e-9)))
        nz = 9 if any(c in WHEEL_ANGLES for c in spec.measured) else 7
        need = memory_estimate(N, make_scheme(spec.scheme, spec.degree).npts, nz, len(spec.parameters))
        need += SIM_ROW_BYTES * log.duration / self._sim_dt()
        have = memory_available()
        if need > MEMORY_SHARE * have:
            raise IdentifyError(
                f"{log.source}: {log.rows} rows ({N:.4g} collocation intervals of at most {self.max_step:.3g} s): "
                f"the fit would need about {need / 1e9:.3g} GB, more than the {MEMORY_SHARE * have / 1e9:.3g} GB "
                f"available (and about {TIME_PER_INTERVAL_S * N * spec.starts / 60:.3g} min of solving for its "
                f"{spec.starts} starts); fit a shorter part of the log, or one sampled less often")
        self.estimates = {"memory_bytes": need, "time_s": TIME_PER_INTERVAL_S * N * spec.starts}

    def set_log(self, log: MeasuredLog) -> None:
        """Fit another log of the same structure (the same rows and measured columns) with
        the NLP already built: its voltages and samples become the NLP's parameters.

        Raises
        ------
        IdentifyError
            If the log's times or columns differ from the ones the fit was built for.
        """
        if log.rows != self.log.rows or not np.array_equal(log.t, self.log.t):
            raise IdentifyError(f"{log.source}: expected the rows of {self.log.source} (the fit was built for them)")
        if any(c not in log.columns for c in self.spec.measured):
            raise IdentifyError(f"{log.source}: expected the measured columns {', '.join(self.spec.measured)}")
        self.log = replace(log, hold=self.spec.voltage_hold)
        _, _, self.Ua, self.Ub = _grid(self.log, self.max_step)
        self._fill_measurements()

    def _fill_measurements(self) -> None:
        """The measurements at the nodes, and their weights 1/std (0: no sample)."""
        nm, N = len(self.spec.measured), self.N
        self.Y = np.zeros((nm, N + 1))
        self.W = np.zeros((nm, N + 1))
        self.samples: dict[str, int] = {}
        for a, c in enumerate(self.spec.measured):
            v = self.log.columns[c]
            ok = np.isfinite(v)
            self.Y[a, self.row_node[ok]] = v[ok]
            self.W[a, self.row_node[ok]] = 1.0 / self.spec.noise[c]
            self.samples[c] = int(ok.sum())
        self.n_obs = int(sum(self.samples.values()))

    # ---- set-up helpers ----------------------------------------------------------------
    def _free_initial_states(self, nz: int) -> tuple[int, ...]:
        """The initial states that are fitted: with ``initial_state: free``, those that
        some measured column depends on (V, Omega, i1, i2 always; x, y if measured; psi
        if psi, x or y is; phi_k if phi_k is); the others keep the problem's ``initial``."""
        if self.spec.initial_state != "free":
            return ()
        m = set(self.spec.measured)
        free = []
        for k, name in enumerate(self.state_names[:nz]):
            if name in ("V", "Omega", "i1", "i2"):
                free.append(k)
            elif name in ("x", "y", "phi1", "phi2") and name in m:
                free.append(k)
            elif name == "psi" and m & {"psi", "x", "y"}:
                free.append(k)
        return tuple(free)

    def _simulator_for(self, robot: Robot) -> Simulator:
        """A simulator of ``robot`` on the fit's model (the conic step QP built once)."""
        sim = Simulator(robot, model=self.model, qp=self._qp)
        self._qp = sim.qp
        return sim

    def _sim_dt(self) -> float:
        return float(min(REPLAY_DT, max(np.min(np.diff(self.log.t)), 1e-5)))

    def _initial_guess_state(self) -> np.ndarray:
        """The physical initial state (nz,): the problem's ``initial``, with the first
        measured sample of each fitted state."""
        ini = self.problem.initial
        z0 = np.array([getattr(ini, n) for n in self.state_names], dtype=float)
        for k in self.free0:
            name = self.state_names[k]
            col = self.log.columns.get(name)
            if col is not None and name in self.spec.measured and np.isfinite(col[0]):
                z0[k] = col[0]
        return z0

    def _simulate(self, robot: Robot, z0: np.ndarray) -> SimulationResult:
        names = ("x", "y", "psi", "V", "Omega", "i1", "i2")
        init = InitialState(**{n: float(z0[k]) for k, n in enumerate(names)},
                            **({"phi1": float(z0[7]), "phi2": float(z0[8])} if z0.size == 9 else {}))
        sim = self._simulator_for(robot)
        return sim.run(init, self.log.schedule(), self.log.duration, self._sim_dt(), name=self.problem.name)

    def point_times(self) -> np.ndarray:
        """(N, npts) times of the collocation points on the log's clock [s]."""
        h = np.diff(self.t_nodes)
        return self.t_nodes[:-1, None] + self.scheme.tau[None, :] * h[:, None]

    def initial_guess(self) -> np.ndarray:
        """The scaled decision vector of the first guess: the parameters at their guesses;
        each measured state at its measured values (missing samples interpolated), the
        others from a simulation with the guessed robot driven by the log's voltages."""
        lay, sc, S = self.tr.layout, self.scaling, self.scheme
        z0 = self._initial_guess_state()
        res = self._simulate(self.problem.robot, z0)
        c = res.columns() if len(res.t) > 1 else None
        tp = self.point_times()
        t_log = self.log.t
        Zp = np.zeros((lay.nz, self.N, S.npts))
        Zend = np.zeros((lay.nz, self.N))
        for k, name in enumerate(self.state_names):
            col = self.log.columns.get(name)
            if name in self.spec.measured and col is not None:
                ok = np.isfinite(col)
                src_t, src_v = t_log[ok], col[ok]
            elif c is not None:
                src_t, src_v = c["t"] + t_log[0], c[name]
            else:
                src_t, src_v = t_log[:1], np.array([z0[k]])
            Zp[k] = np.interp(tp, src_t, src_v)
            Zend[k] = np.interp(self.t_nodes[1:], src_t, src_v)
        Zp[:, 0, 0] = z0
        if S.name == "hermite_simpson":
            Zi = Zp[:, :, 1] / sc.z[:, None]
        else:
            Zi = (Zp[:, :, 1:] / sc.z[:, None, None]).transpose(2, 0, 1).reshape(lay.nz * (S.npts - 1), -1)
        free = np.array([z0[k] / sc.z[k] for k in self.free0])
        Theta = np.tile((self.initial_values / sc.theta)[:, None], (1, self.N))
        return lay.join(free, Theta, Zi, Zend / sc.z[:, None])

    def bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(lbx, ubx) of the scaled decision vector, and the physical (lower, upper) of
        each parameter: ``identify.bounds``, else [0, inf)."""
        lay, sc = self.tr.layout, self.scaling
        lo = np.array([self.spec.bounds.get(k, (0.0, math.inf))[0] for k in self.keys])
        hi = np.array([self.spec.bounds.get(k, (0.0, math.inf))[1] for k in self.keys])
        lbx = np.full(lay.nw, -np.inf)
        ubx = np.full(lay.nw, np.inf)
        free, Th, Zi, Ze = lay.split(lbx)
        _, Th_hi, _, _ = lay.split(ubx)
        lbx = lay.join(free, np.tile((lo / sc.theta)[:, None], (1, self.N)), Zi, Ze)
        ubx = lay.join(lay.split(ubx)[0], np.tile((hi / sc.theta)[:, None], (1, self.N)), *lay.split(ubx)[2:])
        return lbx, ubx, lo, hi

    def progress_line(self, line: str) -> None:
        """Pass ``line`` to the progress callable (if any)."""
        self._progress.write(line)

    def nlp_parameters(self, Y: np.ndarray | None = None) -> np.ndarray:
        """The NLP's parameter vector for this log (or its measurements replaced by ``Y``)."""
        z0 = np.array([getattr(self.problem.initial, n) for n in self.state_names], dtype=float)
        return self.tr.parameters(self.spec.friction_smoothing, 1.0 / self.n_obs, z0, self.Ua, self.Ub,
                                  np.diff(self.t_nodes), self.Y if Y is None else Y, self.W)

    # ---- solve -------------------------------------------------------------------------
    def spread_starts(self, w0: np.ndarray, count: int) -> list[np.ndarray]:
        """``count`` starts beside ``w0``: its states (the initial state from the log's first
        rows), each parameter drawn from its guess times a factor log-uniform in
        [1 / :data:`START_SPREAD`, :data:`START_SPREAD`] (seeded by :data:`START_SEED`)."""
        lay = self.tr.layout
        rng = np.random.default_rng(START_SEED)
        out = []
        for _ in range(count):
            free, Theta, Zi, Zend = lay.split(w0)
            factor = np.exp(rng.uniform(-math.log(START_SPREAD), math.log(START_SPREAD), lay.ntheta))
            out.append(lay.join(free, Theta * factor[:, None], Zi, Zend))
        return out

    def solve_from(self, w0: np.ndarray, par: np.ndarray, lbx: np.ndarray, ubx: np.ndarray) -> dict[str, Any]:
        """One IPOPT solve from ``w0``: {w, status, success, interrupted, iterations, cost}
        (cost 1/2 sum rho(r)^2 of the weighted residuals, chi-square units)."""
        self._progress.k = 0
        self._progress.t0 = time.perf_counter()
        self._progress.lbg = self._progress.ubg = np.zeros(self.tr.ng)
        args = dict(x0=np.clip(w0, lbx, ubx), p=par, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)

        def run() -> dict[str, Any]:
            sol = self.solver(**args)
            stats = self.solver.stats()
            return {"x": np.array(sol["x"]).ravel(), "f": float(sol["f"]), "success": bool(stats.get("success")),
                    "status": str(stats.get("return_status", "unknown")), "iter_count": int(stats.get("iter_count", -1))}

        out = run() if not self.isolate else self._run_isolated(run, args["x0"])
        status = out["status"]
        success = out["success"] or status == "Solved_To_Acceptable_Level"
        interrupted = status in ("User_Requested_Stop", "interrupted")
        if interrupted:
            status, success = "interrupted", False
        return {"w": out["x"], "status": status, "success": success, "interrupted": interrupted,
                "iterations": out["iter_count"], "cost": out["f"] * self.n_obs}

    def _run_isolated(self, run: Callable[[], dict[str, Any]], x0: np.ndarray) -> dict[str, Any]:
        """``run()`` in a child process (:func:`gaussopt.estimation.isolate.solve_in_child`):
        stopped within a second on request, its address space bounded by
        :data:`ISOLATED_MEMORY_FACTOR` times the memory estimate."""
        shared = SharedIterate(self.tr.layout.nw)
        prog = self._progress
        outer_stop = prog.should_stop

        def in_child() -> dict[str, Any]:
            prog.should_stop, prog.sink = (lambda: shared.stop_requested), shared
            return run()

        limit = max(ISOLATED_MEMORY_MIN, ISOLATED_MEMORY_FACTOR * self.estimates["memory_bytes"])
        out = solve_in_child(in_child, shared, outer_stop, limit)
        if "error" in out or "killed" in out:
            x = shared.last()
            status = "interrupted" if "killed" in out else f"failed in the solve's process: {out['error']}"
            return {"x": x if x is not None else x0, "f": math.inf, "success": False, "status": status,
                    "iter_count": shared.count}
        return out

    def _starts_report(self, runs: list[dict[str, Any]], best: int) -> tuple[dict[str, Any], list[str]]:
        """The summary's ``starts`` and the warnings when the starts disagree."""
        info = [{"status": r["status"], "iterations": r["iterations"], "cost": r["cost"],
                 "parameters": dict(zip(self.keys, self.unpack(r["w"])[0].tolist()))} for r in runs]
        done = [k for k, r in enumerate(runs) if r["success"]]
        others = [k for k in done if runs[k]["cost"] - runs[best]["cost"] > DISAGREE_COST]
        report = {"count": len(runs), "requested": self.spec.starts, "seed": START_SEED, "kept": best,
                  "agree": not others, "runs": info}
        warnings = []
        if others:
            worst = max(others, key=lambda k: runs[k]["cost"])
            vals = ", ".join(f"{k.split('.')[-1]} {info[worst]['parameters'][k]:.4g} against "
                             f"{info[best]['parameters'][k]:.4g}" for k in self.keys)
            warnings.append(
                f"the fit's starts disagree: {len(others)} of {len(done)} converged starts ended at a higher cost "
                f"(up to {runs[worst]['cost'] - runs[best]['cost']:.4g} above the best, {runs[best]['cost']:.6g}: "
                f"another local minimum; {vals}); the best is kept" +
                ("" if best == 0 else ", and it is not the one from the first guess"))
        return report, warnings

    def _loss_report(self, w: np.ndarray, par: np.ndarray) -> dict[str, Any]:
        """The loss and, for the robust one, the samples it down-weights (weight
        1 / sqrt(1 + (r / k)^2) below :data:`DOWN_WEIGHT`): their log rows (from 1, as
        the log errors count them), columns and weighted residuals [std]."""
        kind, k = self.spec.loss, self.spec.loss_scale
        out: dict[str, Any] = {"kind": kind}
        if kind != "soft_l1":
            return out
        nm = len(self.spec.measured)
        r = np.array(self.tr.residuals(w, par)).ravel().reshape(self.N + 1, nm)[self.row_node]  # (rows, nm)
        weight = 1.0 / np.sqrt(1.0 + (r / k) ** 2)
        rows, cols = np.nonzero(weight < DOWN_WEIGHT)
        out.update(scale_std=k, down_weighted_count=int(rows.size), down_weighted=[
            {"row": int(i) + 1, "t": float(self.log.t[i]), "column": self.spec.measured[a],
             "residual_std": float(r[i, a]), "weight": float(weight[i, a])} for i, a in zip(rows[:200], cols[:200])])
        return out

    def solve(self, w0: np.ndarray | None = None, replay: bool = True) -> IdentifyResult:
        """Fit from the first guess (or ``w0``) and from ``identify.starts - 1`` spread
        starts (:meth:`spread_starts`), keep the lowest cost (the first start's when it is
        within :data:`DISAGREE_COST` of it), then compute the standard
        errors, the identifiability notes, the trajectory and reactions on the log's rows
        and (with ``replay``) the replay of the fitted robot in the exact simulator."""
        t0 = time.perf_counter()
        if w0 is None:
            w0 = self.initial_guess()
        t_guess = time.perf_counter() - t0
        lbx, ubx, lo, hi = self.bounds()
        par = self.nlp_parameters()
        t1, c1 = time.perf_counter(), time.process_time()
        runs = []
        starts = [w0, *self.spread_starts(w0, self.spec.starts - 1)]
        for k, w_start in enumerate(starts):
            if len(starts) > 1:
                self.progress_line(f"start {k + 1} of {len(starts)}")
            runs.append(self.solve_from(w_start, par, lbx, ubx))
            if runs[-1]["interrupted"]:
                break
        solve_time, solve_cpu = time.perf_counter() - t1, time.process_time() - c1
        done = [k for k, r in enumerate(runs) if r["success"]] or list(range(len(runs)))
        best = min(done, key=lambda k: runs[k]["cost"])
        if runs[0]["success"] and runs[0]["cost"] - runs[best]["cost"] <= DISAGREE_COST:
            best = 0  # the same minimum: the first guess's answer, as a single start gives it
        if runs[-1]["interrupted"]:
            best = len(runs) - 1
        run = runs[best]
        starts, warnings = self._starts_report(runs, best)
        t2 = time.perf_counter()
        fit = self._evaluate(run["w"], par, lo, hi)
        t_post = time.perf_counter() - t2
        result = IdentifyResult(
            name=self.problem.name, source=self.problem.source, log=self.log.source, success=run["success"],
            status=run["status"], interrupted=run["interrupted"],
            iterations=run["iterations"], settings=self.spec, keys=self.keys,
            ipopt_options=dict(self.ipopt_options), problem_raw=self.problem.raw,
            rows=self.log.rows, intervals=self.N, samples=dict(self.samples), **fit,
        )
        result.fit.update(max_step_s=self.max_step, max_step_from=self.max_step_from,
                          estimated_memory_bytes=self.estimates["memory_bytes"],
                          estimated_solve_time_s=self.estimates["time_s"], starts=starts,
                          loss=self._loss_report(run["w"], par))
        result.warnings += warnings
        if self.spec.bootstrap and not run["interrupted"]:
            t4 = time.perf_counter()
            result.fit["bootstrap"] = residual_bootstrap(self, run["w"], par, (lbx, ubx), self.spec.bootstrap)
            for key, sd in result.fit["bootstrap"]["std"].items():
                result.parameters[key]["std_bootstrap"] = sd
            result.timings["bootstrap"] = time.perf_counter() - t4
        result.timings.update({"setup": self.setup_time_s, "guess": t_guess, "solve": solve_time,
                               "solve_cpu": solve_cpu, "covariance_and_reactions": t_post})
        if replay and len(result.trajectory["t"]) > 1:
            t3 = time.perf_counter()
            result.replay = self.replay(result)
            result.timings["replay"] = time.perf_counter() - t3
        return result

    def unpack(self, w: np.ndarray):
        """Physical (theta (ntheta,), z0 (nz,), point states (nz, N, npts), node states
        (nz, N + 1)) of a scaled decision vector."""
        lay, sc, S, N = self.tr.layout, self.scaling, self.scheme, self.N
        free, Theta, Zi, Zend = lay.split(w)
        theta = Theta[:, 0] * sc.theta
        z0 = np.array([getattr(self.problem.initial, n) for n in self.state_names], dtype=float)
        for j, k in enumerate(self.free0):
            z0[k] = free[j] * sc.z[k]
        Zs = np.column_stack([z0, Zend * sc.z[:, None]])
        if S.name == "hermite_simpson":
            Zp = np.stack([Zs[:, :N], Zi * sc.z[:, None], Zs[:, 1:]], axis=2)
        else:
            Zi3 = Zi.reshape(S.npts - 1, lay.nz, N) * sc.z[None, :, None]
            Zp = np.concatenate([Zs[:, :N, None], Zi3.transpose(1, 2, 0)], axis=2)
        return theta, z0, Zp, Zs

    def _evaluate(self, w, par, lo, hi) -> dict[str, Any]:
        """Everything the result holds, from the solution w."""
        spec, lay, sc = self.spec, self.tr.layout, self.scaling
        theta, z0, Zp, Zs = self.unpack(w)
        values = dict(zip(self.keys, theta.tolist()))
        robot = robot_with(self.problem.robot, values)
        # residuals, covariance, identifiability
        r = np.array(self.tr.residuals(w, par)).ravel()
        dof = self.n_obs - lay.nfree - lay.ntheta
        s2 = float(r @ r / dof)
        Jg = self.solver.get_function("nlp_jac_g")(w, par)[1]
        cov, Jt = covariance(Jg, self.tr.residual_jacobian(w, par), lay.estimated, s2)
        scale_est = np.concatenate([sc.z[list(self.free0)], sc.theta])
        cov_phys = cov * np.outer(scale_est, scale_est)
        std = np.sqrt(np.clip(np.diag(cov_phys), 0.0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr_all = cov_phys / np.outer(std, std)
        nf = lay.nfree
        std_theta = std[nf:]
        corr = corr_all[nf:, nf:]
        notes = identifiability(Jt, self.keys, [self.state_names[k] for k in self.free0], corr, theta, lo, hi,
                                sc.theta, sc.z[list(self.free0)])
        known = [name for note in notes for name in note.get("undetermined", ())]
        free_names = [self.state_names[k] for k in self.free0]
        units = np.concatenate([sc.z[list(self.free0)], np.maximum(np.abs(theta), 1e-12 * sc.theta)])
        notes += poorly_determined(cov_phys, free_names + list(self.keys), units, self.keys, known)
        for note in notes:
            for name in note.get("undetermined", ()):
                if name in self.keys:
                    std_theta[self.keys.index(name)] = math.inf
        parameters = {}
        for j, key in enumerate(self.keys):
            parameters[key] = {
                "symbol": IDENTIFIABLE[key], "value": float(theta[j]), "std": float(std_theta[j]),
                "initial": float(self.initial_values[j]), "lower": float(lo[j]), "upper": float(hi[j]),
                "unit": PARAMETER_UNITS.get(key, ""),
                "at_bound": any(n["kind"] == "at_bound" and n["parameters"] == [key] for n in notes),
            }
        initial_state = {}
        for k, name in enumerate(self.state_names):
            fitted = k in self.free0
            initial_state[name] = {"value": float(z0[k]), "fitted": fitted,
                                   "std": float(std[self.free0.index(k)]) if fitted else None}
        # the trajectory on the log's rows
        rows = self.row_node
        nodes = {name: Zs[k] for k, name in enumerate(self.state_names)}
        l, rr = robot.wheels.half_track, robot.wheels.radius
        phid = np.stack(wheel_rates(Zp[3], Zp[4], l, rr))  # (2, N, npts)
        h = np.diff(self.t_nodes)
        if "phi1" not in nodes:  # by quadrature of the collocation polynomial
            inc = h[None, :] * np.einsum("knj,j->kn", phid, self.scheme.B)
            start = np.array([self.problem.initial.phi1, self.problem.initial.phi2])
            phi_nodes = start[:, None] + np.concatenate([np.zeros((2, 1)), np.cumsum(inc, axis=1)], axis=1)
            nodes["phi1"], nodes["phi2"] = phi_nodes
        traj = {"t": self.log.t.copy()}
        for name in ("x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2"):
            traj[name] = nodes[name][rows] + 0.0
        traj["U1"], traj["U2"] = self.log.U[:, 0].copy(), self.log.U[:, 1].copy()
        traj["phi1dot"], traj["phi2dot"] = wheel_rates(traj["V"], traj["Omega"], l, rr)
        traj["stuck1"] = np.zeros(self.log.rows, dtype=int)
        traj["stuck2"] = np.zeros(self.log.rows, dtype=int)
        measured = {c: self.log.columns[c].copy() for c in spec.measured}
        residual_rms = {}
        for c in spec.measured:
            ok = np.isfinite(measured[c])
            d = traj[c][ok] - measured[c][ok]
            residual_rms[c] = float(np.sqrt(np.mean(d**2))) if d.size else math.nan
        reactions, energies = self._reactions(robot, traj, Zp, h)
        g = np.array(self.tr.eval_g(w, par)).ravel()
        return {
            "parameters": parameters, "correlation": corr, "initial_state": initial_state,
            "residual_rms": residual_rms, "residual_variance": s2, "degrees_of_freedom": dof,
            "identifiability": notes, "trajectory": traj, "measured": measured, "reactions": reactions,
            "robot": robot, "max_constraint_violation": float(np.max(np.abs(g), initial=0.0)),
            "energies_at_end": energies,
        }

    def _reactions(self, robot: Robot, traj: dict[str, np.ndarray], Zp: np.ndarray, h: np.ndarray):
        """The reactions at the log's rows (the columns of ``reactions.csv``), with the
        energies integrated along the collocation polynomial by the scheme's quadrature."""
        S, N = self.scheme, self.N
        p = robot.vector()
        n1, n2, _ = robot.static_loads()
        eps = self.spec.friction_smoothing
        l, rr = robot.wheels.half_track, robot.wheels.radius
        # the powers at the collocation points, integrated over each interval
        npt = N * S.npts
        z = Zp.reshape(Zp.shape[0], npt)
        Upts = (self.Ua[:, :, None] + S.tau[None, None, :] * (self.Ub - self.Ua)[:, :, None]).reshape(2, npt)
        x12 = full_state(z, np.zeros((2, npt)), l, rr)
        sgn = np.tanh(x12[8:10] / eps)
        P = np.array(self.model.power.map(npt)(x12, Upts, np.tile(p[:, None], (1, npt)),
                                               np.tile([[n1], [n2]], (1, npt)), np.zeros((2, npt)), sgn))
        inc = (P.reshape(P.shape[0], N, S.npts) @ S.B) * h[None, :]
        E_nodes = np.concatenate([np.zeros((P.shape[0], 1)), np.cumsum(inc, axis=1)], axis=1)
        E_rows = E_nodes[:, self.row_node]
        n = self.log.rows
        energy = np.zeros((n, NPOWER))
        energy[:, :5] = E_rows[:5].T
        z_rows = np.vstack([traj[k] for k in STATE_NAMES])
        x_rows = np.ascontiguousarray(full_state(z_rows, np.vstack([traj["phi1"], traj["phi2"]]), l, rr).T)
        res = SimulationResult(
            name=self.problem.name, t=traj["t"], x=x_rows, U=np.column_stack([traj["U1"], traj["U2"]]),
            stuck=np.zeros((n, 2), dtype=bool), sign=np.tanh(x_rows[:, 8:10] / eps), energy=energy,
            xr=np.zeros((n, 3)), slip=np.zeros((n, 3), dtype=bool), slip_sign=np.zeros((n, 3)),
            params=np.tile(p, (n, 1)),
        )
        sim = self._simulator_for(robot)
        return reaction_columns(sim, res), E_rows[:, -1]

    # ---- replay --------------------------------------------------------------------------
    def replay(self, result: IdentifyResult):
        """Run the fitted robot in the exact simulator (stick and breakaway, dt = 1 ms) from
        the fitted initial state under the logged voltages, and compare with the fit on the
        log's rows: {success, message, max_position_deviation_m, max_heading_deviation_rad,
        max_current_deviation_A}."""
        z0 = np.array([result.initial_state[n]["value"] for n in self.state_names])
        res = self._simulate(result.robot, z0)
        c = res.columns()
        tr = result.trajectory
        t_rel = tr["t"] - tr["t"][0]
        if len(res.t) < 2 or c["t"][-1] < t_rel[-1] - 1e-9:
            return {"success": False, "message": res.message or "replay incomplete",
                    "max_position_deviation_m": math.inf, "max_heading_deviation_rad": math.inf,
                    "max_current_deviation_A": math.inf}
        dev = {k: np.interp(t_rel, c["t"], c[k]) - tr[k] for k in ("x", "y", "psi", "i1", "i2")}
        return {
            "success": bool(res.success), "message": res.message,
            "max_position_deviation_m": float(np.max(np.hypot(dev["x"], dev["y"]))),
            "max_heading_deviation_rad": float(np.max(np.abs(dev["psi"]))),
            "max_current_deviation_A": float(max(np.max(np.abs(dev["i1"])), np.max(np.abs(dev["i2"])))),
        }


def identify(problem: Problem | str | os.PathLike, log: MeasuredLog | str | os.PathLike | None = None, *,
             overrides: dict | None = None, progress: Callable[[str], None] | None = None,
             should_stop: Callable[[], bool] | None = None, replay: bool = True) -> IdentifyResult:
    """Identify the parameters named in a problem's ``identify`` section from a measured
    log, and estimate the reactions along the fitted motion.

    Parameters
    ----------
    problem : Problem, or a problem file or the name of a shipped problem
    log : MeasuredLog or path, optional
        Default: the section's ``log``, relative to the problem file.
    overrides, progress, should_stop : see :class:`Identifier`.

    Returns
    -------
    IdentifyResult
        ``success`` and ``status`` are IPOPT's; :meth:`IdentifyResult.save` writes the folder
        that ``gaussopt identify --out`` writes.
    """
    if not isinstance(problem, Problem):
        problem = load_problem(problem)
    if log is None:
        log = default_log_path(problem)
    return Identifier(problem, log, overrides=overrides, progress=progress, should_stop=should_stop).solve(replay=replay)


def default_log_path(problem: Problem) -> Path:
    """The log a problem's ``identify.log`` names, relative to the problem file.

    Raises
    ------
    IdentifyError
        Without an ``identify`` section or a ``log`` in it."""
    spec = problem.identify
    if spec is None:
        raise IdentifyError(f"{problem.source}: identify: missing required key (`identify` needs an identify section)")
    if spec.log is None:
        raise IdentifyError(f"{problem.source}: identify.log: missing: give the log with --log or as identify.log")
    p = Path(spec.log)
    return p if p.is_absolute() else Path(problem.source).parent / p

