"""Time stepping: the Gauss step QP at every RK4 stage, with exact stick and breakaway.

The state is ``x = (q, qdot, i1, i2)`` (12,) with ``q = (x, y, psi, phi1, phi2)``. Each
output step of length ``dt`` is integrated by classical RK4 whose stage accelerations are
the KKT solution of the step QP (:mod:`gaussopt.gauss`), followed by a projection of the
velocities onto the rolling constraints (eq. 2) in the kinetic-energy metric, which keeps
``|A(q) qdot|`` at rounding level.

Rolling friction (eq. 16) is a hybrid state per wheel:

- *rolling* with spin sign ``s_k``: the friction moment ``-delta N_k s_k`` is applied;
- *stuck*: ``phi_k'' = 0`` is a constraint of the QP and its multiplier is the friction
  moment, valid while ``|M_fr,k| <= delta N_k``.

Events split a step so that RK4 keeps its order between them: a voltage switch, a rolling
wheel whose spin rate reaches zero (located by root finding, then held or reversed as the
conic QP with the friction bound decides), and a stuck wheel whose holding moment reaches
the bound (breakaway).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .gauss import GaussQP, QPError
from .model import Model, build_model
from .params import Robot
from .problem import InitialState, Problem, VoltageSchedule

TRAJECTORY_COLUMNS = (
    "t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2", "U1", "U2",
    "phi1dot", "phi2dot", "stuck1", "stuck2",
)
"""Columns of ``trajectory.csv`` (SI units, radians; ``stuck_k`` is 1 while wheel k is
held by static rolling friction)."""

MAX_EVENTS_PER_STEP = 50
CHUNK = 64
"""Steps per call of the compiled step loop (``mapaccum``) on the fast path."""


class SimulationError(RuntimeError):
    """The simulation stopped: the message says when, which quantity and the likely cause."""


@dataclass(frozen=True)
class Event:
    t: float
    """Time [s]."""
    wheel: int
    """1 or 2."""
    kind: str
    """``stick`` (the wheel stops and is held), ``reverse`` (it stops and turns the other
    way), ``breakaway`` (a stuck wheel starts to turn)."""


@dataclass
class SimulationResult:
    """The outcome of :func:`simulate`.

    ``t`` (n,) [s]; ``x`` (n, 12) states; ``U`` (n, 2) the voltages in force from each
    ``t``; ``stuck`` (n, 2) bool; ``sign`` (n, 2) the friction sign s_k of each wheel (the
    direction it rolls in, or last rolled in); ``energy`` (n, 4) [J] the energies of
    :attr:`gaussopt.model.Model.power` accumulated from t = 0. Rows after a failure are not
    included.
    """

    name: str
    t: np.ndarray
    x: np.ndarray
    U: np.ndarray
    stuck: np.ndarray
    sign: np.ndarray
    energy: np.ndarray
    success: bool = True
    status: str = "completed"
    message: str = ""
    wall_time_s: float = 0.0
    events: list[Event] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return max(len(self.t) - 1, 0)

    def columns(self) -> dict[str, np.ndarray]:
        """The trajectory as named columns (see :data:`TRAJECTORY_COLUMNS`)."""
        x = self.x + 0.0  # no negative zeros in the output
        psi = x[:, 2]
        V = x[:, 5] * np.cos(psi) + x[:, 6] * np.sin(psi)
        return {
            "t": self.t, "x": x[:, 0], "y": x[:, 1], "psi": psi, "V": V, "Omega": x[:, 7],
            "phi1": x[:, 3], "phi2": x[:, 4], "i1": x[:, 10], "i2": x[:, 11],
            "U1": self.U[:, 0], "U2": self.U[:, 1],
            "phi1dot": x[:, 8], "phi2dot": x[:, 9],
            "stuck1": self.stuck[:, 0].astype(int), "stuck2": self.stuck[:, 1].astype(int),
        }

    def final_state(self) -> dict[str, float]:
        c = self.columns()
        keys = ("t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2")
        return {k: float(c[k][-1]) for k in keys} if len(self.t) else {}

    def plot(self, outdir) -> list:
        """Write the standard plots (path, speeds, electrical) into ``outdir``."""
        from . import plotting

        return plotting.plot_run(self.columns(), outdir)


def initial_vector(init: InitialState, robot: Robot) -> np.ndarray:
    """The state (12,) of an initial condition given by (V, Omega): qdot = H(q) (V, Omega)
    (eq. 3-4), so the rolling constraints hold exactly."""
    l, r = robot.wheels.half_track, robot.wheels.radius
    c, s = math.cos(init.psi), math.sin(init.psi)
    qd = [init.V * c, init.V * s, init.Omega, (init.V + l * init.Omega) / r, (init.V - l * init.Omega) / r]
    return np.array([init.x, init.y, init.psi, init.phi1, init.phi2, *qd, init.i1, init.i2], dtype=float)


class Simulator:
    """Step the robot through time. Build once (the CasADi Functions and the conic solver
    are made here), run many times.

    Parameters
    ----------
    robot : Robot
    model : Model, optional
        Reuse an already built model (it does not depend on the parameter values).
    """

    def __init__(self, robot: Robot, model: Model | None = None, qp: GaussQP | None = None):
        self.robot = robot
        self.model = model if model is not None else build_model()
        self.qp = qp if qp is not None else GaussQP(self.model)
        self.p = robot.vector()
        self.N = np.array(robot.static_loads()[:2])
        self.bound = robot.rolling_friction * self.N
        self.has_friction = robot.rolling_friction > 0.0
        self._chunk = _compiled_chunk(self.model)

    def _fast_steps(self, k, nsteps, split, sigma):
        """How many steps from k the compiled loop may take: none while a wheel is stuck
        (breakaway is watched step by step), and never across a split step."""
        if np.any(sigma > 0):
            return 0
        stop = min(k + CHUNK, nsteps)
        nxt = np.flatnonzero(split[k:stop])
        return int(nxt[0]) if len(nxt) else stop - k

    def _accepted(self, x, Xc, s):
        """How many leading steps of a compiled chunk are valid: up to (not including) the
        first step that ends non-finite or in which a rolling wheel's spin reaches zero (a
        friction event, handled on the slow path)."""
        m = Xc.shape[1]
        bad = ~np.all(np.isfinite(Xc), axis=0)
        if self.has_friction:
            prev = np.column_stack([x[8:10], Xc[8:10, :-1]])
            crossed = (s[:, None] * Xc[8:10] <= 0.0) & (Xc[8:10] != prev)
            bad |= crossed.any(axis=0)
        idx = np.flatnonzero(bad)
        return int(idx[0]) if len(idx) else m

    # ---- low-level pieces -------------------------------------------------------------
    def _step(self, x, U, sigma, s, h):
        return self._step_energy(x, U, sigma, s, h)[0]

    def _step_energy(self, x, U, sigma, s, h):
        """U is (U at the start of the step (2,), its slope dU/dt (2,))."""
        xn, dE = self.model.step(x, U[0], self.p, self.N, sigma, s, h, U[1])
        return np.array(xn).ravel(), np.array(dE).ravel()

    def _lam_f(self, x, sigma, s):
        return np.array(self.model.kkt(x, self.p, self.N, sigma, s)[2]).ravel()

    def decide(self, x, sigma, s, forced=()):
        """Friction state of the wheels at rest, from the conic QP with the friction bound.

        Wheels whose spin rate is exactly zero (and not in ``forced``, a tuple of wheel
        indices whose state the caller fixes) are candidates: a candidate stays stuck if the
        moment that holds it is inside the bound, and otherwise rolls in the direction in
        which the bounded friction lets it accelerate.
        """
        sigma = np.array(sigma, dtype=float)
        s = np.array(s, dtype=float)
        if not self.has_friction:
            return np.zeros(2), np.where(x[8:10] >= 0, 1.0, -1.0)
        cand = np.array([x[8 + k] == 0.0 and k not in forced for k in range(2)])
        if not cand.any():
            return sigma, s
        sol = self.qp.conic(x, self.p, self.N, cand, s)
        for k in range(2):
            if not cand[k]:
                continue
            if abs(sol.lam_f[k]) < self.bound[k] * (1.0 - 1e-9):
                sigma[k] = 1.0
            else:
                sigma[k] = 0.0
                s[k] = -math.copysign(1.0, sol.lam_f[k])
        return sigma, s

    def _event_value(self, kind, k, x, s, sigma):
        """Signed event function: positive before the event, negative after."""
        if kind == "stop":
            return s[k] * x[8 + k]
        return self.bound[k] - abs(self._lam_f(x, sigma, s)[k])

    def _locate(self, kind, k, x0, U, sigma, s, h):
        """Step length in (0, h] at which the event function crosses zero (Illinois)."""
        a, b = 0.0, h
        fa = self._event_value(kind, k, x0, s, sigma)
        fb = self._event_value(kind, k, self._step(x0, U, sigma, s, h), s, sigma)
        if fa <= 0.0:
            return 0.0
        side = 0
        for _ in range(100):
            c = (a * fb - b * fa) / (fb - fa) if fb != fa else 0.5 * (a + b)
            if not (a < c < b):
                c = 0.5 * (a + b)
            fc = self._event_value(kind, k, self._step(x0, U, sigma, s, c), s, sigma)
            if fc > 0.0:
                a, fa = c, fc
                if side == 1:
                    fb *= 0.5
                side = 1
            else:
                b, fb = c, fc
                if side == -1:
                    fa *= 0.5
                side = -1
            if b - a <= 1e-15 * max(h, 1e-300) + 1e-18 or fc == 0.0:
                break
        return b

    def _pending(self, x, xn, sigma, s):
        """Events that happen within the step x -> xn."""
        if not self.has_friction:
            return []
        out = []
        for k in range(2):
            if sigma[k] == 0.0 and s[k] * xn[8 + k] <= 0.0 and xn[8 + k] != x[8 + k]:
                out.append(("stop", k))
            elif sigma[k] == 1.0 and abs(self._lam_f(xn, sigma, s)[k]) > self.bound[k]:
                out.append(("break", k))
        return out

    def advance(self, x, U, h, sigma, s, t0, events):
        """Integrate over [t0, t0 + h], splitting at friction events. ``U`` is the pair
        (voltages at t0 (2,), their slope (2,)) [V, V/s]: the voltages are linear in t here.

        Returns the new (x, sigma, s) and the energies (4,) [J] of
        :attr:`gaussopt.model.Model.power` over the interval."""
        remaining = h
        t = t0
        energy = np.zeros(4)
        for _ in range(MAX_EVENTS_PER_STEP):
            xn, dE = self._step_energy(x, U, sigma, s, remaining)
            pending = self._pending(x, xn, sigma, s)
            if not pending:
                return xn, sigma, s, energy + dE
            located = [(self._locate(kind, k, x, U, sigma, s, remaining), kind, k) for kind, k in pending]
            h_ev, kind, k = min(located)
            if h_ev > 0.0:
                x, dE = self._step_energy(x, U, sigma, s, h_ev)
                energy += dE
                U = (U[0] + h_ev * U[1], U[1])
            remaining -= h_ev
            t += h_ev
            sigma = sigma.copy()
            s = s.copy()
            before = (sigma.copy(), s.copy())
            if kind == "stop":
                sig_k = sigma.copy()
                sig_k[k] = 1.0
                x = np.array(self.model.project(x, self.p, sig_k)).ravel()  # phi_k' := 0
                sigma, s = self.decide(x, sigma, s)
            else:
                lam = self._lam_f(x, sigma, s)[k]
                sigma[k] = 0.0
                s[k] = -math.copysign(1.0, lam)
                sigma, s = self.decide(x, sigma, s, forced=(k,))
            events.extend(_transitions(t, before, (sigma, s), stopped=k if kind == "stop" else None))
            if remaining <= 0.0:
                return x, sigma, s, energy
        raise SimulationError(
            f"t = {t0:.6g} s: more than {MAX_EVENTS_PER_STEP} friction events in one step "
            "(stick-slip chatter); reduce dt"
        )

    # ---- the run ----------------------------------------------------------------------
    def run(
        self,
        initial: InitialState,
        schedule: VoltageSchedule,
        duration: float,
        dt: float = 1e-3,
        name: str = "run",
        progress: Callable[[float], None] | None = None,
    ) -> SimulationResult:
        """Simulate from ``initial`` under ``schedule`` for ``duration`` [s] in steps ``dt``.

        Never raises for a failure inside the run: the result then has ``success=False``,
        the rows computed so far and a message naming the time, quantity and likely cause.
        """
        wall0 = time.perf_counter()
        nsteps = int(round(duration / dt))
        if abs(nsteps * dt - duration) > 1e-9 * max(duration, 1.0):
            nsteps = int(math.ceil(duration / dt))
        t_grid = np.arange(nsteps + 1) * dt
        X = np.empty((nsteps + 1, 12))
        Ug = np.empty((nsteps + 1, 2))
        stuck = np.zeros((nsteps + 1, 2), dtype=bool)
        sign = np.ones((nsteps + 1, 2))
        energy = np.zeros((nsteps + 1, 4))
        E = np.zeros(4)
        events: list[Event] = []

        x = initial_vector(initial, self.robot)
        sigma = np.zeros(2)
        s = np.where(x[8:10] >= 0, 1.0, -1.0)
        status, message, success = "completed", "", True
        n_done = 0
        try:
            sigma, s = self.decide(x, sigma, s)
            events.extend(_transitions(0.0, (np.zeros(2), s), (sigma, s)))
            X[0], Ug[0], stuck[0], sign[0] = x, schedule.at(0.0), sigma > 0, s
            n_done = 1
            breaks = np.array(schedule.breakpoints(), dtype=float)
            tau = self.robot.electrical_time_constant
            tol = 1e-9 * dt
            nudge = 0.0 if schedule.hold == "linear" else tol  # right-continuous switches
            # steps with a voltage switch strictly inside must be split: slow path
            split = np.zeros(nsteps + 1, dtype=bool)
            for tb in breaks:
                j = int(math.floor(tb / dt))
                if 0 <= j < nsteps and t_grid[j] + tol < tb < t_grid[j + 1] - tol:
                    split[j] = True
            k = 0
            next_report = 0
            while k < nsteps:
                m = self._fast_steps(k, nsteps, split, sigma)
                if m > 0:
                    tj = t_grid[k : k + CHUNK]
                    if len(tj) < CHUNK:
                        tj = np.concatenate([tj, np.full(CHUNK - len(tj), tj[-1])])
                    Useq = np.array([schedule.at(t + nudge) for t in tj]).T
                    dUseq = np.array([schedule.slope(t + tol) for t in tj]).T
                    Xc, dEc = self._chunk(x, Useq, self.p, self.N, sigma, s, dt, dUseq)
                    Xc, dEc = np.array(Xc), np.array(dEc)
                    ok = self._accepted(x, Xc[:, :m], s)
                    for j in range(ok):
                        E = E + dEc[:, j]
                        X[k + 1 + j], energy[k + 1 + j] = Xc[:, j], E
                        Ug[k + 1 + j] = schedule.at(t_grid[k + 1 + j] + nudge)
                        stuck[k + 1 + j], sign[k + 1 + j] = False, s
                    if ok:
                        x = Xc[:, ok - 1].copy()
                        k += ok
                        n_done = k + 1
                    if ok == m:
                        continue
                # one step on the slow path: switches and friction events located exactly
                t0, t1 = t_grid[k], t_grid[k + 1]
                inner = breaks[(breaks > t0 + tol) & (breaks < t1 - tol)]
                cuts = [t0, *inner.tolist(), t1]
                for a, b in zip(cuts[:-1], cuts[1:]):
                    U = (np.array(schedule.at(a + nudge), dtype=float), np.array(schedule.slope(a + tol), dtype=float))
                    x, sigma, s, dE = self.advance(x, U, b - a, sigma, s, a, events)
                    E += dE
                if not np.all(np.isfinite(x)):
                    bad = [n for n, v in zip(_STATE_LABELS, x) if not np.isfinite(v)]
                    raise SimulationError(
                        f"t = {t1:.6g} s: non-finite {', '.join(bad)}; "
                        + (f"dt = {dt:g} s is large against L/R = {tau:g} s" if dt > 0.5 * tau else "check the parameters")
                    )
                X[k + 1], Ug[k + 1], stuck[k + 1], sign[k + 1] = x, schedule.at(t1 + nudge), sigma > 0, s
                energy[k + 1] = E
                k += 1
                n_done = k + 1
                if progress is not None and (k >= next_report or k == nsteps):
                    progress(k / nsteps)
                    next_report = k + max(nsteps // 50, 1)
        except (SimulationError, QPError) as exc:
            success, status, message = False, "failed", str(exc)
        except KeyboardInterrupt:
            success, status, message = False, "interrupted", "interrupted by the user"
        return SimulationResult(
            name=name, t=t_grid[:n_done], x=X[:n_done], U=Ug[:n_done], stuck=stuck[:n_done],
            sign=sign[:n_done], energy=energy[:n_done],
            success=success, status=status, message=message,
            wall_time_s=time.perf_counter() - wall0, events=events,
        )


_CHUNKS: dict = {}


def _compiled_chunk(model: Model):
    """The model's step, mapped over CHUNK steps with ``mapaccum`` and compiled (cached per
    model object in this process, and on disk across processes)."""
    key = id(model)
    if key not in _CHUNKS:
        from .compiled import compiled

        chunk = model.step.mapaccum("step_chunk", CHUNK, [0], [0])
        _CHUNKS.clear()
        _CHUNKS[key] = compiled([chunk], "gaussopt_step")["step_chunk"]
    return _CHUNKS[key]


def _transitions(t, before, after, stopped=None):
    """The friction-state changes between two (sigma, s) pairs, as events."""
    out = []
    for k in range(2):
        (sb, db), (sa, da) = (before[0][k], before[1][k]), (after[0][k], after[1][k])
        if sb == 0.0 and sa == 1.0:
            out.append(Event(t, k + 1, "stick"))
        elif sb == 1.0 and sa == 0.0:
            out.append(Event(t, k + 1, "breakaway"))
        elif sa == 0.0 and da != db:
            out.append(Event(t, k + 1, "reverse"))
        elif k == stopped:
            out.append(Event(t, k + 1, "roll"))
    return out


_STATE_LABELS = ("x", "y", "psi", "phi1", "phi2", "xdot", "ydot", "Omega", "phi1dot", "phi2dot", "i1", "i2")


def simulate(problem: Problem, simulator: Simulator | None = None, progress=None) -> SimulationResult:
    """Run a problem's voltage schedule. ``problem.voltages`` and ``problem.simulation``
    must be present (the loader guarantees they come together)."""
    if problem.voltages is None or problem.simulation is None:
        raise ValueError(f"{problem.source}: the problem has no voltages/simulation section")
    sim = simulator if simulator is not None else Simulator(problem.robot)
    return sim.run(
        problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
        name=problem.name, progress=progress,
    )


def constraint_drift(sim: Simulator, result: SimulationResult) -> float:
    """max over the rows of |A(q) qdot| (eq. 2) [m/s]."""
    if len(result.t) == 0:
        return 0.0
    n = len(result.t)
    res = sim.model.constraint_residual.map(n)(result.x.T, np.tile(sim.p[:, None], (1, n)))
    return float(np.abs(np.array(res)).max())


def summary(problem: Problem, result: SimulationResult, sim: Simulator) -> dict:
    """The content of ``summary.json``."""
    from .problem import describe

    return {
        "name": problem.name,
        "source": problem.source,
        "problem": problem.raw,
        "derived": describe(problem),
        "success": result.success,
        "status": result.status,
        "message": result.message,
        "complete": result.status == "completed",
        "steps": result.steps,
        "dt": problem.simulation.dt,
        "duration": problem.simulation.duration,
        "t_end": float(result.t[-1]) if len(result.t) else 0.0,
        "wall_time_s": result.wall_time_s,
        "final_state": result.final_state(),
        "max_constraint_residual": constraint_drift(sim, result),
        "events": [{"t": float(e.t), "wheel": e.wheel, "kind": e.kind} for e in result.events],
    }
