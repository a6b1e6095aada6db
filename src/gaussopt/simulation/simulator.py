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
conic QP with the friction bound decides), a stuck wheel whose holding moment reaches
the bound (breakaway), and a kink of a road table (the distance travelled reaching one of
its points: each part of the step is taken on its own linear piece).

On a road the model reads a window of the road's pieces (:class:`gaussopt.simulation.
disturbances.RoadWindow`) that moves with the robot: the compiled loop's steps are kept up
to the first whose RK4 stages could leave its window (then the window moves), or come near
a table's kink (then the step is taken here, split at the kink).
"""

from __future__ import annotations

import math
import os
import time
from typing import Callable

import numpy as np

from ..model.cache import get_model, process_cache
from ..model.calls import shared
from ..model.compiled import compiled_by_source
from ..model.graph import NPOWER, ROAD_WINDOW, Model, ModelKind
from ..model.loop import LOOP_WINDOW, row_function, row_size
from ..model.qp import GaussQP, QPError
from ..problem.files import load_problem
from ..problem.robot import Robot
from ..problem.specs import InitialState, Problem, VoltageSchedule
from .disturbances import LoadChange, Road, RoadWindow, TableRoad, realise
from .result import Event, SimulationResult
from .steploop import CHUNK, compiled_chunk, tiled

MAX_EVENTS_PER_STEP = 50
class SimulationError(RuntimeError):
    """The simulation stopped: the message says when, which quantity and the likely cause."""


HOLD_MARGIN = 1e-6
""":meth:`Simulator.decide` holds every candidate without the conic QP when the forces that
would hold them are all within this fraction inside their bounds (the QP's own test is
1e-9 inside: the two cannot decide apart by rounding)."""

MAX_SPLITS = 6
"""How many times the event path halves a step in which the step QP fails at an event
(its active-set solver at its iteration limit, as a step too coarse for fast friction
dynamics can bring about): a step of dt may end as 2^6 = 64 parts of dt / 64, each with its
events located exactly, before the run stops. A step whose QPs succeed is never split, so
such runs give the same numbers as before. (Stick-slip chatter, more than
:data:`MAX_EVENTS_PER_STEP` events in a step, is not split: halving it resolved the events
but not the physics, whose energy balance then missed by 22 % in the case that was tried.)"""


ELEMENTS = ("spin1", "spin2", "long1", "long2", "lat")
"""Friction elements: the wheels' rolling friction (eq. 16), then, with wheel slip, the
contacts' longitudinal (wheels 1, 2) and lateral (axle) friction."""


def initial_vector(init: InitialState, robot: Robot) -> np.ndarray:
    """The state (12,) of an initial condition given by (V, Omega): qdot = H(q) (V, Omega)
    (eq. 3-4), so the rolling constraints hold exactly."""
    l, r = robot.wheels.half_track, robot.wheels.radius
    c, s = math.cos(init.psi), math.sin(init.psi)
    qd = [init.V * c, init.V * s, init.Omega, (init.V + l * init.Omega) / r, (init.V - l * init.Omega) / r]
    return np.array([init.x, init.y, init.psi, init.phi1, init.phi2, *qd, init.i1, init.i2], dtype=float)


FLAT_TABLE = (np.array([-1e9, 1e9]), np.zeros(2))
"""The (grid, heights) inputs of the flat model: the two-point table of no road (ignored)."""

EVENT_FUNCTIONS = ("loads", "step", "kkt_slip", "constraint_residual", "project_slip", "kkt", "qp_slip",
                   "energy_rp", "mass_matrix_rp", "row")
"""The model's Functions that the event path calls (with the step QP's data for the conic
QP, the energies and mass matrix of a load change, and the row vector of the reactions at
a row that the compiled loop does not give, :func:`gaussopt.model.loop.row_function`)."""


class EventCalls:
    """The event path's Functions (:data:`EVENT_FUNCTIONS`, attributes of the same names),
    called through their buffers (:mod:`gaussopt.model.calls`)."""

    def __init__(self, functions: dict):
        self.functions = functions
        for name in EVENT_FUNCTIONS:
            setattr(self, name, shared(functions[name]))


_EVENT_CALLS: dict[tuple[ModelKind, bool], EventCalls] = process_cache("simulator.event_calls")


def event_calls(kind: ModelKind, model: Callable[[], Model], compiled: bool = True) -> EventCalls:
    """The event path's Functions of a model of ``kind``, made once per process: compiled
    to C (:func:`gaussopt.model.compiled.compiled_by_source`: a warm cache loads them without
    building ``model()``; the same numbers as CasADi's virtual machine), or, with ``compiled``
    False, the model's own Functions evaluated by the virtual machine."""
    key = (kind, compiled)
    if key not in _EVENT_CALLS:
        def build():
            m = model()
            return [row_function(m) if name == "row" else getattr(m, name) for name in EVENT_FUNCTIONS]

        if compiled:
            fns = compiled_by_source(f"gaussopt_events{kind.tag}", f"kind {kind}: " + " ".join(EVENT_FUNCTIONS),
                                     list(EVENT_FUNCTIONS), build)
        else:
            fns = dict(zip(EVENT_FUNCTIONS, build()))
        _EVENT_CALLS[key] = EventCalls(fns)
    return _EVENT_CALLS[key]


class Simulator:
    """Step the robot through time. Build once, run many times.

    The model's CasADi graph is built only when something needs it: the compiled step
    loop, the event path's Functions and the report of the reactions are loaded from the
    compile cache by the model's kind and the source that builds them
    (:func:`gaussopt.model.compiled.compiled_by_source`), so a process that finds them
    there never builds it.

    Parameters
    ----------
    robot : Robot
    model : Model, optional
        Reuse an already built model (it does not depend on the parameter values); it must
        take a road table of the size the road needs.
    road : Road, optional
        The road profile (eq. 17). Its suspension is the robot's ``suspension_*``.
    payload_path : callable, optional
        t -> (r, r', r'') (6,): the prescribed path of the moving payload (mass
        ``robot.moving_payload_mass``) in the platform frame from A.
    compile_events : bool
        Evaluate the event path's Functions (the general RK4 step, the loads, the KKT solve,
        the conic QP's data) as compiled C (:func:`event_calls`) rather than in CasADi's
        virtual machine: the same numbers, about five times faster per call, and loaded
        from the cache without building the model's graph.
    """

    def __init__(self, robot: Robot, model: Model | None = None, qp: GaussQP | None = None,
                 road: Road | None = None, payload_path: Callable[[float], np.ndarray] | None = None,
                 compile_events: bool = True):
        self.robot = robot
        self.road = road
        self.payload_path = payload_path
        with_payload = payload_path is not None
        if road is None:
            self.grid, self.heights = FLAT_TABLE
            self.kind = ModelKind(2, with_payload)
        else:
            self.grid = self.heights = None
            self.kind = ModelKind(ROAD_WINDOW, with_payload, road.uniform)
        if model is not None:
            if model.payload != with_payload:
                raise ValueError("the model's moving payload does not match the payload path given")
            if (model.road_points, model.road_uniform) != (self.kind.road_points, self.kind.uniform):
                raise ValueError(f"the model reads road windows of {model.road_points} pieces "
                                 f"(uniform: {model.road_uniform}), the road needs {self.kind.road_points} "
                                 f"(uniform: {self.kind.uniform})")
        self._model = model
        self._table = road if isinstance(road, TableRoad) else None
        self._win: RoadWindow | None = None
        """The road window of the event path's steps (a sampled road)."""
        self._loop_win: RoadWindow | None = None
        """The road window of the compiled loop."""
        self._lock: int | None = None
        """The table piece that the event path's steps read, between two kinks."""
        self._dt = 1e-3
        self._qp = qp
        self._compile_events = compile_events
        self._calls: EventCalls | None = None
        self._set_robot(robot)

    @property
    def model(self) -> Model:
        """The model (the process's model of :attr:`kind`, built on first use, or the one given)."""
        if self._model is None:
            self._model = get_model(self.kind.road_points, self.kind.payload, self.kind.uniform)
        return self._model

    @property
    def qp(self) -> GaussQP:
        """The step QP with friction bounds (:class:`gaussopt.model.qp.GaussQP`), made on
        first use from the event path's Functions (or the one given)."""
        if self._qp is None:
            ev = self._ev
            self._qp = GaussQP.of_functions(self.kind, ev.functions["kkt"], ev.functions["qp_slip"])
        return self._qp

    @qp.setter
    def qp(self, qp: GaussQP) -> None:
        self._qp = qp

    @property
    def _ev(self) -> EventCalls:
        """The event path's Functions (:func:`event_calls`), loaded on first use."""
        if self._calls is None:
            self._calls = event_calls(self.kind, lambda: self.model, self._compile_events)
        return self._calls

    def _set_robot(self, robot: Robot) -> None:
        self.robot = robot
        self.p = robot.vector()
        self.N = np.array(robot.static_loads()[:2])
        """Static normal loads [N] (the loads in force follow the road: :meth:`loads`)."""
        self.bound = robot.rolling_friction * self.N
        self.has_friction = robot.rolling_friction > 0.0
        self.slip_model = robot.slip_friction > 0.0
        self._chunk = compiled_chunk(self.kind, self.p, lambda: self.model)

    # ---- low-level pieces -------------------------------------------------------------
    def _rp(self, t: float) -> np.ndarray:
        """The moving payload's (r, r', r'') at t (zeros without one)."""
        return np.zeros(6) if self.payload_path is None else np.asarray(self.payload_path(t), dtype=float)

    def _rp_many(self, ts: np.ndarray) -> np.ndarray:
        if self.payload_path is None:
            return np.zeros((len(ts), 6))
        return np.array([self._rp(t) for t in ts])

    def _rp3_many(self, ts: np.ndarray, h: float) -> np.ndarray:
        """(len(ts), 18): :meth:`_rp3` at each time."""
        if self.payload_path is None:
            return np.zeros((len(ts), 18))
        return np.array([self._rp3(t, h) for t in ts])

    def _rp3(self, t: float, h: float) -> np.ndarray:
        if self.payload_path is None:
            return np.zeros(18)
        return np.concatenate([self._rp(t), self._rp(t + 0.5 * h), self._rp(t + h)])

    # ---- the road under the robot -------------------------------------------------------
    def _piece(self, s: float) -> np.ndarray:
        """The road piece under s (PIECE,): the locked table piece on the event path, else
        the road's."""
        if self._lock is not None:
            return self._table.piece(self._lock)
        if self._table is not None:
            return self._table.pieces_at(np.array([s]))[0]
        return self._event_window(s).piece(s)

    def _event_window(self, s: float) -> RoadWindow:
        """The window of ROAD_WINDOW pieces for the event path's steps at s (a sampled road):
        kept while s is in its middle half, else made anew around s."""
        w = self._win
        if w is None or not w.holds(s - 0.25 * (w.hi - w.lo), s + 0.25 * (w.hi - w.lo)):
            if w is not None and not math.isfinite(s):
                return w  # a diverged state: its numbers are NaN whatever the window
            w = self._win = self.road.window(s if math.isfinite(s) else 0.0, ROAD_WINDOW)
        return w

    def _step_window(self, x, xr) -> RoadWindow:
        if self._table is not None:
            if self._lock is None:
                self._lock_piece(x, xr, None)
            return self._table.locked(self._lock, ROAD_WINDOW)
        return self._event_window(xr[2])

    def _lock_piece(self, x, xr, direction) -> None:
        """Lock the table piece of the next step from s: the one the robot moves into
        (``direction`` +1 or -1; None: the sign of V, forward at rest)."""
        if direction is None:
            V = math.cos(x[2]) * x[5] + math.sin(x[2]) * x[6]
            direction = -1 if V < 0.0 else 1
        self._lock = int(self._table.index(xr[2], "right" if direction > 0 else "left"))

    def _loop_window(self, x, xr) -> tuple[RoadWindow, bool]:
        """The compiled loop's road window at the state, and whether it is new: made anew
        (7/8 of it ahead of the robot) when the robot is within one step's travel of
        its edge, or when :meth:`run` dropped it."""
        s = xr[2]
        w = self._loop_win
        reach = 4.0 * abs(x[5]) + 4.0 * abs(x[6])  # [m/s]: a bound of |V| with a margin
        if w is not None and w.holds(s - reach * self._dt, s + reach * self._dt):
            return w, False
        V = math.cos(x[2]) * x[5] + math.sin(x[2]) * x[6]
        self._loop_win = self.road.window(s, LOOP_WINDOW, 0.875 if V >= 0 else 0.125)
        return self._loop_win, True

    def _road_accepted(self, xr, XRc, win: RoadWindow) -> tuple[int, int]:
        """Of the road states after the steps of a compiled chunk (m, 3): how many leading
        steps keep their RK4 stages in the loop's window, and how many come nowhere near a
        kink of a table. The stages of a step from s_a to s_b lie within |s_b - s_a| of
        [s_a, s_b] (their speeds are the step's to O(h)); a step is kept if that range, widened
        once more, is inside the window (and holds no kink)."""
        m = XRc.shape[0]
        if m == 0:
            return 0, 0
        s = np.concatenate([[xr[2]], XRc[:, 2]])
        a, b = s[:-1], s[1:]
        d = 2.0 * np.abs(b - a)
        lo, hi = np.minimum(a, b) - d, np.maximum(a, b) + d
        out = (lo < win.lo) | ~(hi < win.hi)  # NaN: not kept
        first = int(np.argmax(out)) if out.any() else m
        kinks = self.road.kinks
        if not len(kinks):
            return first, m
        near = np.searchsorted(kinks, hi, side="right") > np.searchsorted(kinks, lo, side="left")
        return first, int(np.argmax(near)) if near.any() else m

    def loads(self, x, xr, t: float = 0.0) -> np.ndarray:
        """Normal loads (N1, N2) [N] at a state (static without a road)."""
        if self.road is not None:
            return self._ev.loads(x, xr, self.p, self._piece(xr[2]), self._rp(t))[0]
        return self._ev.loads(x, xr, self.p, self.grid, self.heights, self._rp(t))[0]

    def _bounds(self, x, xr, t, N=None) -> np.ndarray:
        """Friction bounds of the five elements at a state (``N``: its normal loads, if
        known)."""
        N = self.loads(x, xr, t) if N is None else N
        mu = self.robot.slip_friction
        return np.concatenate([self.robot.rolling_friction * N, mu * np.array([N[0], N[1], N[0] + N[1]])])

    def _step_energy(self, x, xr, U, mode, h, t):
        """One RK4 step from time t; U is (U at the start of the step (2,), its slope dU/dt
        (2,)); mode is (held (5,), sign (5,))."""
        held, sg = mode
        if self.road is None:
            grid, heights = self.grid, self.heights
        else:
            win = self._step_window(x, xr)
            grid, heights = win.grid, win.pieces
        xn, xrn, dE = self._ev.step(
            x, xr, U[0], self.p, grid, heights, held[:2], sg[:2], 1 - held[2:], sg[2:], h, U[1],
            self._rp3(t, h),
        )
        if self.road is not None and self._table is None:  # (a table's step reads one piece)
            s0, s1 = xr[2], xrn[2]
            d = 2.0 * abs(s1 - s0)  # the stages' reach, as in _road_accepted
            if not win.holds(min(s0, s1) - d, max(s0, s1) + d) and np.isfinite(s1):
                raise SimulationError(
                    f"t = {t:.6g} s: the robot travels {abs(s1 - s0):.3g} m in one step, too far for the "
                    f"road window of a step ({ROAD_WINDOW} of the road's intervals of {self.road.ds:.3g} m); "
                    "reduce dt"
                )
        return xn, xrn, dE

    def _step(self, x, xr, U, mode, h, t):
        return self._step_energy(x, xr, U, mode, h, t)[:2]

    def _forces(self, x, xr, mode, t, N=None) -> np.ndarray:
        """Forces of the five friction elements from the KKT solve: the friction moments of
        stuck wheels and the contact forces (long1, long2, lat); ``N``: the state's normal
        loads, if known."""
        held, sg = mode
        N = self.loads(x, xr, t) if N is None else N
        _, lam, lam_f, _, _ = self._ev.kkt_slip(x, self.p, N, held[:2], sg[:2], 1 - held[2:], sg[2:], self._rp(t))
        return np.concatenate([lam_f, lam[6:9]])

    def row_vector(self, x, xr, U, mode, t: float, p: np.ndarray | None = None,
                   rp: np.ndarray | None = None) -> np.ndarray:
        """The row vector of the reactions (:func:`gaussopt.model.loop.row_layout`) at a row
        (its state, road state, voltages (2,), friction state (held (5,), sign (5,)), time,
        parameters (by default the robot's) and payload state (by default the path's at t)),
        from the KKT solve at the row (:func:`gaussopt.model.loop.row_function`); the road
        piece is the road's under it."""
        held, sg = mode
        p = self.p if p is None else p
        rp = self._rp(t) if rp is None else rp
        road = [self.grid, self.heights] if self.road is None else [self.road.pieces_at(np.array([xr[2]]))[0]]
        return self._ev.row(x, xr, U, p, *road, held[:2] > 0, sg[:2], held[2:] == 0, sg[2:], rp)[0]

    def _holding(self, x, xr, mode, t) -> tuple[np.ndarray, np.ndarray]:
        """(:meth:`_bounds`, :meth:`_forces`) at a state, from one evaluation of its loads."""
        N = self.loads(x, xr, t)
        return self._bounds(x, xr, t, N), self._forces(x, xr, mode, t, N)

    def _velocities(self, x) -> np.ndarray:
        """Velocities of the five friction elements: spin rates and slip velocities."""
        res = self._ev.constraint_residual(x, self.p)[0]  # lat, long1, long2
        return np.array([x[8], x[9], res[1], res[2], res[0]])

    def decide(self, x, xr, mode, forced=(), t: float = 0.0):
        """Friction state of the elements that can change it here, from the conic QP.

        Candidates are the wheels whose spin rate is exactly zero and, with wheel slip, the
        contacts that do not slide (and not those in ``forced``, indices whose state the
        caller fixes). A candidate stays held if the force that holds it is inside its
        bound, and otherwise moves in the direction in which the bounded friction lets it.
        """
        held, sg = (np.array(m, dtype=float) for m in mode)
        if not self.has_friction and not self.slip_model:
            return held, sg
        cand = np.zeros(5, dtype=bool)
        if self.has_friction:
            cand[:2] = [x[8 + k] == 0.0 and k not in forced for k in range(2)]
        if self.slip_model:
            cand[2:] = [(held[2 + j] == 1.0 or False) and (2 + j) not in forced for j in range(3)]
        if not cand.any():
            return held, sg
        N = self.loads(x, xr, t)
        bound = self._bounds(x, xr, t, N)
        # every candidate held: the KKT solve of that state gives the forces that hold
        # them; all well inside their bounds, that state is the conic QP's solution (its
        # optimality conditions hold, and a margin far above rounding keeps the decision
        # the QP's), and the QP is not needed
        trial = held.copy()
        trial[cand] = 1.0
        holding = self._forces(x, xr, (trial, sg), t, N)
        if all(abs(holding[e]) < bound[e] * (1.0 - HOLD_MARGIN) for e in np.flatnonzero(cand)):
            return trial, sg
        contacts = (held[2:] == 1.0) if self.slip_model else None
        sol = self.qp.conic(
            x, self.p, N, cand[:2], sg[:2],
            contacts=contacts, slip=(1 - held[2:]) if self.slip_model else None, vs=sg[2:],
            rp=self._rp(t),
        )
        force = np.concatenate([sol.lam_f, sol.lam[6:]])
        for e in np.flatnonzero(cand):
            if abs(force[e]) < bound[e] * (1.0 - 1e-9):
                held[e] = 1.0
            else:
                held[e] = 0.0
                sg[e] = -math.copysign(1.0, force[e])
        return held, sg

    def _event_value(self, kind, e, x, xr, mode, t, holding=None):
        """Signed event function: positive before the event, negative after (``holding``:
        the state's :meth:`_holding`, if known)."""
        if kind == "kink":  # e = (the kink's distance, +1 crossing it forward, -1 backward)
            return e[1] * (e[0] - xr[2])
        if kind == "stop":
            return mode[1][e] * self._velocities(x)[e]
        bound, force = self._holding(x, xr, mode, t) if holding is None else holding
        return bound[e] - abs(force[e])

    def _locate(self, kind, e, h, recall: "_Recall"):
        """Step length in (0, h] at which the event function of (kind, e) crosses zero
        (Illinois), along the steps of ``recall`` (:class:`_Recall`: the step's start and
        what the searches of the same step computed so far)."""
        a, b = 0.0, h
        fa = recall.value(kind, e, 0.0)
        fb = recall.value(kind, e, h)
        if fa <= 0.0:
            return 0.0
        side = 0
        for _ in range(100):
            c = (a * fb - b * fa) / (fb - fa) if fb != fa else 0.5 * (a + b)
            if not (a < c < b):
                c = 0.5 * (a + b)
            fc = recall.value(kind, e, c)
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

    def _pending(self, x, xn, xrn, mode, t):
        """Events that happen within the step x -> xn (and xr -> xrn)."""
        held, sg = mode
        out = []
        if self._lock is not None:  # a table: the step left its piece through a kink
            lo, hi = self._table.piece_range(self._lock)
            if xrn[2] > hi:
                out.append(("kink", (hi, 1)))
            elif xrn[2] < lo:
                out.append(("kink", (lo, -1)))
        active = np.zeros(5, dtype=bool)
        active[:2] = self.has_friction
        active[2:] = self.slip_model
        if not active.any():
            return out
        v0, v1 = self._velocities(x), self._velocities(xn)
        force = None
        for e in np.flatnonzero(active):
            if held[e] == 0.0:
                if sg[e] * v1[e] <= 0.0 and v1[e] != v0[e]:
                    out.append(("stop", e))
            else:
                if force is None:
                    bound, force = self._holding(xn, xrn, mode, t)
                if abs(force[e]) > bound[e]:
                    out.append(("break", e))
        return out

    def _hold_element(self, x, mode, e, t):
        """Set an element's velocity to exactly zero (projection with it held)."""
        held = mode[0].copy()
        held[e] = 1.0
        return self._ev.project_slip(x, self.p, held[:2], 1 - held[2:], self._rp(t))[0]

    def advance(self, x, xr, U, h, mode, t0, events, splits: int = MAX_SPLITS):
        """Integrate over [t0, t0 + h], splitting at friction events and at the kinks of a
        road table. ``U`` is the pair (voltages at t0 (2,), their slope (2,)) [V, V/s]: the
        voltages are linear in t here.

        Where the step QP fails at an event of the interval, the interval is taken as two
        halves, each the same way, at most ``splits`` times deep (:data:`MAX_SPLITS`); the
        events of the failed attempt are dropped.

        Returns the new (x, xr, mode) and the energies (5,) [J] of
        :attr:`gaussopt.model.Model.power_slip` over the interval."""
        mark = len(events)
        try:
            return self._advance(x, xr, U, h, mode, t0, events)
        except QPError as exc:
            if splits <= 0:
                raise
            failed = exc
        finally:
            self._lock = None
        del events[mark:]
        half = 0.5 * h
        try:
            x1, xr1, mode1, e1 = self.advance(x, xr, U, half, mode, t0, events, splits - 1)
            x2, xr2, mode2, e2 = self.advance(x1, xr1, (U[0] + half * U[1], U[1]), half, mode1, t0 + half, events,
                                              splits - 1)
        except QPError as exc:
            if splits < MAX_SPLITS:
                raise
            raise type(exc)(f"{failed} (and again with the step split into {2 ** MAX_SPLITS} parts of "
                            f"{h / 2 ** MAX_SPLITS:.3g} s)") from None
        return x2, xr2, mode2, e1 + e2

    def _advance(self, x, xr, U, h, mode, t0, events):
        remaining = h
        t = t0
        energy = np.zeros(NPOWER)
        direction = None  # the side of a table's kink to go on with (None: from V)
        for _ in range(MAX_EVENTS_PER_STEP):
            if self._table is not None:
                self._lock_piece(x, xr, direction)
            xn, xrn, dE = self._step_energy(x, xr, U, mode, remaining, t)
            pending = self._pending(x, xn, xrn, mode, t + remaining)
            if not pending:
                return xn, xrn, mode, energy + dE
            recall = _Recall(self, x, xr, U, mode, t)
            recall.seed(remaining, xn, xrn)
            located = [(self._locate(kind, e, remaining, recall), kind, e) for kind, e in pending]
            h_ev, kind, e = min(located)
            if h_ev > 0.0:
                x, xr, dE = self._step_energy(x, xr, U, mode, h_ev, t)
                energy += dE
                U = (U[0] + h_ev * U[1], U[1])
            remaining -= h_ev
            t += h_ev
            if kind == "kink":  # on at the kink, on the piece beyond it
                direction = e[1]
                if remaining <= 0.0:
                    return x, xr, mode, energy
                continue
            direction = None
            before = (mode[0].copy(), mode[1].copy())
            if kind == "stop":
                x = self._hold_element(x, mode, e, t)  # its velocity := 0
                held = mode[0].copy()
                held[e] = 1.0  # a candidate to stay held: the conic QP decides
                mode = self.decide(x, xr, (held, mode[1].copy()), t=t)
            else:
                held, sg = mode[0].copy(), mode[1].copy()
                force = self._forces(x, xr, mode, t)[e]
                held[e] = 0.0
                sg[e] = -math.copysign(1.0, force)
                mode = self.decide(x, xr, (held, sg), forced=(e,), t=t)
            events.extend(_transitions(t, before, mode, stopped=e if kind == "stop" else None))
            if remaining <= 0.0:
                return x, xr, mode, energy
        raise SimulationError(
            f"t = {t0:.6g} s: more than {MAX_EVENTS_PER_STEP} events in one step "
            "(friction: stick-slip chatter; or kinks of a road table); reduce dt"
        )

    def _fast_steps(self, k, nsteps, split_steps, held):
        """How many steps from k the compiled loop may take: none while a wheel is stuck
        or with wheel slip (breakaway is watched step by step), and never across a split
        step (``split_steps``, sorted step indices)."""
        if held[0] > 0 or held[1] > 0 or self.slip_model:
            return 0
        stop = min(k + CHUNK, nsteps)
        if len(split_steps):
            j = int(np.searchsorted(split_steps, k))
            if j < len(split_steps) and split_steps[j] < stop:
                return int(split_steps[j]) - k
        return stop - k

    def _accepted(self, x, Xc, s):
        """How many leading steps of a compiled chunk (rows of states ``Xc`` (m, 12)) are
        valid: up to (not including) the first step in which a rolling wheel's spin reaches
        zero (a friction event, handled on the slow path). Non-finite and exploding states
        are :class:`_Watch`'s."""
        m = Xc.shape[0]
        if not self.has_friction or m == 0:
            return m
        w = Xc[:, 8:10]
        if (w * s > 0.0).all():  # no spin rate reaches zero or changes sign: nothing crossed
            return m
        prev = np.vstack([x[8:10], w[:-1]])
        crossed = ((s * w <= 0.0) & (w != prev)).any(axis=1)
        first = int(np.argmax(crossed))
        return first if crossed[first] else m

    def _load_change(self, x, change: LoadChange, t: float = 0.0) -> np.ndarray:
        """Switch to the robot with the payload; with ``drop``, the velocity jump of a
        plastic impact by the impulsive Gauss principle: Mbar' qd+ = Mbar qd- along the
        motions the constraints allow (qd = H(q) pi, eq. 3)."""
        old_p = self.p
        rp = self._rp(t)
        T_before = float(self._ev.energy_rp(x, old_p, rp)[0][0])
        self._set_robot(change.robot)
        if change.mode != "drop":
            self.load_energy = float(self._ev.energy_rp(x, self.p, rp)[0][0]) - T_before
            return x
        q, qd = x[:5], x[5:10]
        l, r = change.robot.wheels.half_track, change.robot.wheels.radius
        c, s = math.cos(q[2]), math.sin(q[2])
        Hm = np.array([[c, 0.0], [s, 0.0], [0.0, 1.0], [1 / r, l / r], [1 / r, -l / r]])
        M_old = self._ev.mass_matrix_rp(q, old_p, rp)[0]
        M_new = self._ev.mass_matrix_rp(q, self.p, rp)[0]
        # the payload arrives with no horizontal velocity: its momentum adds nothing
        pi = np.linalg.solve(Hm.T @ M_new @ Hm, Hm.T @ M_old @ qd)
        x = x.copy()
        x[5:10] = Hm @ pi
        self.load_energy = float(self._ev.energy_rp(x, self.p, rp)[0][0]) - T_before
        return x

    # ---- the run ----------------------------------------------------------------------
    def run(
        self,
        initial: InitialState,
        schedule: VoltageSchedule,
        duration: float,
        dt: float = 1e-3,
        name: str = "run",
        progress: Callable[[float], None] | None = None,
        load_change: LoadChange | None = None,
        on_block: Callable[[SimulationResult], None] | None = None,
        block_rows: int = 8192,
        should_stop: Callable[[], bool] | None = None,
        controller: Callable[[float, np.ndarray, np.ndarray], VoltageSchedule] | None = None,
        control_steps: int = 0,
    ) -> SimulationResult:
        """Simulate from ``initial`` under ``schedule`` for ``duration`` [s] in steps ``dt``.

        Never raises for a failure inside the run: the result then has ``success=False``,
        the rows computed so far and a message naming the time, quantity and likely cause.

        With ``on_block``, the rows are handed over in blocks of at most ``block_rows``
        (each a :class:`SimulationResult` of consecutive rows) as they are computed, and
        memory stays flat however long the run; the returned result then holds the last
        block's rows and the run's status, events and ``rows_total``.

        ``should_stop`` is polled between steps; when it returns True the run ends with the
        status ``interrupted`` (as it does on KeyboardInterrupt), keeping its rows.

        With a ``controller``, the voltages are decided in closed loop: every
        ``control_steps`` steps (from t = 0 on) the run pauses and calls
        ``controller(t, x, xr)`` with the time [s], the state (12,) and the road state (3,)
        (copies), which returns the schedule in force from t on (``schedule`` is then only
        the one before the first call). The compiled chunks stop at those times; a knot of
        the returned schedule inside a step splits it, as any voltage switch does.
        """
        wall0 = time.perf_counter()
        robot0 = self.robot
        self.load_energy = 0.0
        self._dt, self._lock = dt, None
        nsteps = int(round(duration / dt))
        if abs(nsteps * dt - duration) > 1e-9 * max(duration, 1.0):
            nsteps = int(math.ceil(duration / dt))
        events: list[Event] = []
        rows = _Rows(nsteps + 1 if on_block is None else min(block_rows, nsteps + 1), len(self.p),
                     row_size(self.kind.payload), self.payload_path is not None)

        def emit(final: bool = False):
            if on_block is None:
                return
            rows.flush(lambda count: on_block(rows.block(self, name, events, n=count)))
            if final and rows.n:
                on_block(rows.block(self, name, events))
                rows.clear()

        def settle():
            """The row vector of the last row, if the loop left it to the next step."""
            j = rows.n - 1
            if j >= 0 and not rows.have[j]:
                mode_j = (rows.held[j], rows.sgn[j])
                rows.q[j] = self.row_vector(rows.x[j], rows.xr[j], rows.U[j], mode_j, rows.t[j], rows.par[j])
                rows.have[j] = True
                emit()

        x = initial_vector(initial, self.robot)
        xr = np.zeros(3)
        held = np.array([0.0, 0.0, 1.0, 1.0, 1.0])
        sg = np.concatenate([np.where(x[8:10] >= 0, 1.0, -1.0), np.ones(3)])
        mode = (held, sg)
        status, message, success = "completed", "", True
        E = np.zeros(NPOWER)

        def record(x, xr, mode, t_row):
            U_row = schedule.at(t_row + nudge)
            rows.add(t_row, x, xr, mode, self.p, U_row, E, self._rp(t_row),
                     self.row_vector(x, xr, U_row, mode, t_row))
            emit()

        tol = 1e-9 * dt
        if controller is not None and control_steps < 1:
            raise ValueError("run: a controller needs control_steps >= 1")

        def switches(schedule):
            """Breakpoints, the steps they split, the nudge of right-continuous knots."""
            breaks = list(schedule.breakpoints())
            if load_change is not None and 0.0 < load_change.time < duration:
                breaks.append(load_change.time)
            breaks = np.array(sorted(breaks), dtype=float)
            # steps with a switch strictly inside must be split: slow path
            split = set()
            for tb in breaks:
                j = int(math.floor(tb / dt))
                if 0 <= j < nsteps and j * dt + tol < tb < (j + 1) * dt - tol:
                    split.add(j)
            nudge = 0.0 if schedule.hold == "linear" else tol  # right-continuous switches
            return breaks, np.array(sorted(split), dtype=int), nudge

        breaks, split_steps, nudge = switches(schedule)
        watch = _Watch(self.robot, schedule, dt)
        u_seen = watch.u_max

        def control(k):
            """At a control instant: the controller's schedule from k dt on."""
            nonlocal schedule, breaks, split_steps, nudge, watch, u_seen
            if controller is None or k % control_steps or k >= nsteps:
                return
            schedule = controller(k * dt, x.copy(), xr.copy())
            breaks, split_steps, nudge = switches(schedule)
            watch = _Watch(self.robot, schedule, dt, u_seen)
            u_seen = watch.u_max

        k = 0
        try:
            mode = self.decide(x, xr, mode)
            events.extend(_transitions(0.0, (np.array([0.0, 0.0, 1, 1, 1]), mode[1]), mode))
            control(0)
            record(x, xr, mode, 0.0)
            pending_load = load_change if (load_change is not None and load_change.time < duration) else None
            k = 0
            next_report = 0

            def report(k):
                nonlocal next_report
                if progress is not None and (k >= next_report or k == nsteps):
                    progress(k / nsteps)
                    next_report = k + max(nsteps // 50, 1)

            while k < nsteps:
                if should_stop is not None and should_stop():
                    raise KeyboardInterrupt
                if pending_load is not None and pending_load.time <= k * dt + tol:
                    settle()
                    x = self._load_change(x, pending_load, k * dt)
                    mode = self.decide(x, xr, mode, t=k * dt)
                    watch = _Watch(self.robot, schedule, dt, u_seen)
                    pending_load = None
                limit = nsteps
                if pending_load is not None:
                    limit = min(nsteps, int(math.floor((pending_load.time + tol) / dt)))
                if controller is not None:
                    limit = min(limit, (k // control_steps + 1) * control_steps)
                m = min(self._fast_steps(k, nsteps, split_steps, mode[0]), max(limit - k, 0))
                if m > 0:
                    # CHUNK steps by the compiled loop, written straight into the rows from
                    # rows.n on; the first ok of them are kept
                    loop, j = self._chunk, rows.n
                    tj = loop.voltages(schedule, k, dt, nudge, tol)
                    if self.payload_path is not None:
                        loop.rp3[...] = self._rp3_many(tj[:CHUNK], dt)
                    if self.road is None:
                        grid, heights, win, fresh = self.grid, self.heights, None, False
                    else:
                        win, fresh = self._loop_window(x, xr)
                        grid, heights = win.grid, win.pieces
                    prev = rows.q[j - 1].copy() if j > 0 and rows.have[j - 1] else None
                    # the row vector of step i's start, row j - 1 + i, to q_from_prev[j + i]
                    loop.run(x, xr, E, self.p, grid, heights, mode[1][:2], dt, rows.x[j:j + CHUNK],
                             rows.xr[j:j + CHUNK], rows.energy[j:j + CHUNK], rows.q_from_prev[j:j + CHUNK])
                    if prev is not None:  # row j - 1 has its own (from the event path)
                        rows.q[j - 1] = prev
                    elif j > 0:
                        rows.have[j - 1] = True
                    Xc = rows.x[j:j + m]
                    ok = self._accepted(x, Xc, mode[1][:2])
                    ok = min(ok, watch.first_bad(Xc[:ok]))
                    road_cut = False
                    if win is not None:  # steps whose stages stay in the window, away from kinks
                        in_window, off_kinks = self._road_accepted(xr, rows.xr[j:j + ok], win)
                        road_cut = in_window < min(ok, off_kinks)
                        ok = min(ok, in_window, off_kinks)
                    if ok:
                        x, xr, E = Xc[ok - 1].copy(), rows.xr[j + ok - 1].copy(), rows.energy[j + ok - 1].copy()
                        if controller is not None and (k + ok) % control_steps == 0:
                            control(k + ok)  # before the row is kept: its U is the new one's
                            loop.U[ok] = schedule.at(tj[ok] + nudge)
                        rp = self._rp_many(tj[1:ok + 1]) if self.payload_path is not None else None
                        rows.commit(tj[1:ok + 1], loop.U[1:ok + 1], mode, self.p, rp, ok < CHUNK)
                        emit()
                        k += ok
                        report(k)
                    if ok == m:
                        continue
                    if road_cut and (ok or not fresh):  # the window moves with the robot
                        self._loop_win = None
                        continue
                # one step on the slow path: switches and friction events located exactly
                settle()
                t0, t1 = k * dt, (k + 1) * dt
                inner = breaks[(breaks > t0 + tol) & (breaks < t1 - tol)]
                cuts = [t0, *inner.tolist(), t1]
                for a, b in zip(cuts[:-1], cuts[1:]):
                    if pending_load is not None and abs(a - pending_load.time) <= tol:
                        x = self._load_change(x, pending_load, a)
                        mode = self.decide(x, xr, mode, t=a)
                        watch = _Watch(self.robot, schedule, dt, u_seen)
                        pending_load = None
                    U = (np.array(schedule.at(a + nudge), dtype=float), np.array(schedule.slope(a + tol), dtype=float))
                    x, xr, mode, dE = self.advance(x, xr, U, b - a, mode, a, events)
                    E += dE
                watch.check(t1, x, xr)
                k += 1
                control(k)
                record(x, xr, mode, t1)
                report(k)
        except SimulationError as exc:
            success, status, message = False, "failed", str(exc)
        except QPError as exc:  # (its message has no time: the run's step says when)
            success, status = False, "failed"
            message = (f"t = {k * dt:.6g} s: {exc}; likely cause: dt = {dt:g} s is coarse for the friction "
                       "events here (the step QP decides them); reduce dt")
        except KeyboardInterrupt:
            success, status, message = False, "interrupted", "interrupted by the user"
        finally:
            slip_model = self.slip_model
            load_energy = self.load_energy
            if rows.n and not rows.have[rows.n - 1]:
                j = rows.n - 1
                rows.q[j] = self.row_vector(rows.x[j], rows.xr[j], rows.U[j], (rows.held[j], rows.sgn[j]),
                                            rows.t[j], rows.par[j])
                rows.have[j] = True
            self._set_robot(robot0)
        emit()
        total = rows.total
        # all rows (the buffer is not reused: views), or the last (partial) block
        last = rows.block(self, name, events, copy=on_block is not None)
        emit(final=True)
        last.success, last.status, last.message = success, status, message
        last.wall_time_s = time.perf_counter() - wall0
        last.events = events
        last.slip_model = slip_model
        last.load_energy = load_energy
        last.rows_total = total
        return last


class _Recall:
    """What the event searches of one step of the event path (:meth:`Simulator._locate`)
    computed, by step length c from the step's start (x0, xr0) at t0: the state after the
    step of length c, and the friction bounds and forces there.

    Several events pending in one step search along the same steps when their event
    functions agree (both wheels of a symmetric robot break away from rest at the same
    instant): the second search then costs no call. A result is reused only if everything
    its calls read is the same: the step's road window (the same object), the state (the
    same bits) and the road piece under it (the same bits); so the numbers are those of
    the searches computed one by one."""

    def __init__(self, sim: "Simulator", x0, xr0, U, mode, t0: float):
        self.sim, self.x0, self.xr0, self.U, self.mode, self.t0 = sim, x0, xr0, U, mode, t0
        self._steps: dict[float, tuple] = {}
        self._values: dict[float, tuple] = {}

    def _window(self):
        sim = self.sim
        return None if sim.road is None else sim._step_window(self.x0, self.xr0)

    def seed(self, c: float, x, xr) -> None:
        """The step of length c, taken already (its window: the one in use now)."""
        self._steps[c] = (self._window(), x, xr)

    def state(self, c: float):
        """(x, xr) after a step of length c (the start itself for c = 0)."""
        if c == 0.0:
            return self.x0, self.xr0
        win = self._window()
        hit = self._steps.get(c)
        if hit is not None and hit[0] is win:
            return hit[1], hit[2]
        x, xr = self.sim._step(self.x0, self.xr0, self.U, self.mode, c, self.t0)
        self._steps[c] = (win, x, xr)
        return x, xr

    def value(self, kind, e, c: float) -> float:
        """The event function of (kind, e) after a step of length c
        (:meth:`Simulator._event_value`)."""
        sim, t = self.sim, self.t0 + c
        x, xr = self.state(c)
        if kind != "break":
            return sim._event_value(kind, e, x, xr, self.mode, t)
        piece = sim._piece(xr[2]).tobytes() if sim.road is not None else b""
        key = (x.tobytes(), xr.tobytes(), piece)
        hit = self._values.get(c)
        if hit is None or hit[0] != key:
            hit = (key, sim._holding(x, xr, self.mode, t))
            self._values[c] = hit
        return sim._event_value(kind, e, x, xr, self.mode, t, hit[1])


class _Watch:
    """Watches a run for divergence: non-finite values, and states far beyond what the
    motors can produce (a current 100 times the stall current of the largest voltage, a
    speed 100 times the no-load speed), which mean the integration has blown up."""

    def __init__(self, robot: Robot, schedule: VoltageSchedule, dt: float, u_floor: float = 1.0):
        U = max(max(abs(u) for u in schedule.U1), max(abs(u) for u in schedule.U2), u_floor)
        self.u_max = U
        """The largest |U| [V] the thresholds are made for (a closed-loop run keeps the
        largest so far: its schedules cover one control period each)."""
        mo, r = robot.motors, robot.wheels.radius
        self.i_max = 100.0 * U / mo.resistance
        self.w_max = 100.0 * U / (mo.gear_ratio * mo.constant)  # wheel spin rate [rad/s]
        self.dt, self.tau = dt, robot.electrical_time_constant
        self.v_max = self.w_max * r
        self._bounds = np.array([self.w_max, self.w_max, self.i_max, self.i_max])  # spin rates, currents

    def _cause(self) -> str:
        if self.dt > 0.5 * self.tau:
            return f"likely cause: dt = {self.dt:g} s is large against L/R = {self.tau:g} s; reduce dt"
        return "likely cause: a parameter far out of range (check the masses and inertias), or dt too large"

    def first_bad(self, Xc: np.ndarray) -> int:
        """Index of the first row of a chunk of states (m, 12) that is non-finite or
        exploding (m if none is)."""
        m = Xc.shape[0]
        if m == 0:
            return 0
        # cheap test first: NaN and Inf never go away, so a finite last state and bounded
        # maxima mean the whole chunk is fine (a NaN fails the comparisons)
        if np.isfinite(Xc[-1]).all() and (np.abs(Xc[:, 8:12]) <= self._bounds).all():
            return m
        bad = ~np.isfinite(Xc).all(axis=1)
        bad |= np.abs(Xc[:, 10:12]).max(axis=1) > self.i_max
        bad |= np.abs(Xc[:, 8:10]).max(axis=1) > self.w_max
        idx = np.flatnonzero(bad)
        return int(idx[0]) if len(idx) else m

    def check(self, t: float, x: np.ndarray, xr: np.ndarray) -> None:
        full = np.concatenate([x, xr])
        if not np.all(np.isfinite(full)):
            bad = [n for n, v in zip(_STATE_LABELS, full) if not np.isfinite(v)]
            raise SimulationError(f"t = {t:.6g} s: non-finite {', '.join(bad)}; {self._cause()}")
        for k in range(2):
            if abs(x[10 + k]) > self.i_max:
                raise SimulationError(
                    f"t = {t:.6g} s: current i{k + 1} = {x[10 + k]:.3g} A is exploding "
                    f"(over {self.i_max:.3g} A, 100 x the stall current); {self._cause()}"
                )
            if abs(x[8 + k]) > self.w_max:
                raise SimulationError(
                    f"t = {t:.6g} s: spin rate phi{k + 1}dot = {x[8 + k]:.3g} rad/s is exploding "
                    f"(over 100 x the no-load speed); {self._cause()}"
                )


class _Rows:
    """The rows of a run, kept in preallocated arrays of a fixed capacity.

    The arrays have CHUNK rows more than the capacity: the compiled step loop writes its
    states, road states and energies straight into ``x[n:n + CHUNK]``, ``xr[...]`` and
    ``energy[...]``, and the row vectors at its steps' starts into ``q[n - 1:n - 1 + CHUNK]``
    (``q`` has one row more in front, for the start of a block); :meth:`commit` then keeps
    the leading rows that are valid. ``have[j]`` says whether row j's row vector is known
    (the last row that the loop made gets it from the step that starts from it)."""

    def __init__(self, capacity: int, npar: int, nrow: int, payload: bool = False):
        self.capacity = capacity
        size = capacity + CHUNK
        widths = {"t": 1, "x": 12, "xr": 3, "U": 2, "held": 5, "sgn": 5, "par": npar, "energy": NPOWER}
        if payload:
            widths["rp"] = 6
        # one allocation, carved into contiguous arrays: one large block is reused by the
        # allocator from run to run (or backed by huge pages) where many are not
        buf = np.empty(size * sum(widths.values()) + (size + 1) * nrow)
        a = 0
        for name, w in widths.items():
            view = buf[a : a + size * w]
            setattr(self, name, view if name == "t" else view.reshape(size, w))
            a += size * w
        self.q_from_prev = buf[a:].reshape(size + 1, nrow)
        """The row vectors, from one row before the first: ``q_from_prev[j + 1]`` is row j's."""
        self.q = self.q_from_prev[1:]
        self.have = np.zeros(size, dtype=bool)
        if not payload:
            self.rp = None
        self.n = 0
        self.total = 0

    def add(self, t, x, xr, mode, p, U, E, rp, q) -> None:
        j = self.n
        self.t[j], self.x[j], self.xr[j], self.U[j] = t, x, xr, U
        self.held[j], self.sgn[j], self.par[j], self.energy[j] = mode[0], mode[1], p, E
        self.q[j], self.have[j] = q, True
        if self.rp is not None:
            self.rp[j] = rp
        self.n += 1
        self.total += 1

    def commit(self, t, U, mode, p, rp, last_known: bool) -> None:
        """Keep ``len(t)`` rows from ``n`` on whose x, xr, energy and row vectors (but the
        last's, unless ``last_known``) are already in place, with their times, voltages,
        friction state, parameters (and payload states)."""
        j, c = self.n, len(t)
        self.t[j : j + c], self.U[j : j + c] = t, U
        held, sgn, par = tiled(mode[0], mode[1], p)
        self.held[j : j + c], self.sgn[j : j + c], self.par[j : j + c] = held[:c], sgn[:c], par[:c]
        self.have[j : j + c - 1] = True
        self.have[j + c - 1] = last_known
        if self.rp is not None:
            self.rp[j : j + c] = rp
        self.n += c
        self.total += c

    def flush(self, emit) -> None:
        """Hand over full blocks (``emit(count)`` takes the first ``count`` rows) whose row
        vectors are all known, moving the rows after them to the front."""
        cap = self.capacity
        while self.n > cap or (self.n == cap and self.have[cap - 1]):
            emit(cap)
            rest = self.n - cap
            for a in self._arrays():
                a[:rest] = a[cap : self.n]
            self.n = rest

    def _arrays(self):
        out = [self.t, self.x, self.xr, self.U, self.held, self.sgn, self.par, self.energy, self.q, self.have]
        return out + ([self.rp] if self.rp is not None else [])

    def clear(self) -> None:
        self.n = 0

    def block(self, sim: "Simulator", name: str, events, copy: bool = True, n: int | None = None) -> SimulationResult:
        """The first n rows held (all by default), as a result (copies, or views when the
        buffer is not reused)."""
        n = self.n if n is None else n
        c = (lambda a: a.copy()) if copy else (lambda a: a)  # noqa: E731
        return SimulationResult(
            name=name, t=c(self.t[:n]), x=c(self.x[:n]), U=c(self.U[:n]),
            stuck=self.held[:n, :2] > 0, sign=c(self.sgn[:n, :2]), energy=c(self.energy[:n]),
            xr=c(self.xr[:n]), slip=self.held[:n, 2:] == 0, slip_sign=c(self.sgn[:n, 2:]),
            params=c(self.par[:n]), road=sim.road, events=list(events), slip_model=sim.slip_model,
            rows_total=self.total - (self.n - n), rp=c(self.rp[:n]) if self.rp is not None else None,
            quantities=c(self.q[:n]),
        )


def _transitions(t, before, after, stopped=None):
    """The friction-state changes between two (held, sign) pairs, as events."""
    out = []
    for e in range(5):
        (hb, sb), (ha, sa) = (before[0][e], before[1][e]), (after[0][e], after[1][e])
        wheel = (1, 2, 1, 2, 0)[e]
        element = ("spin", "spin", "long", "long", "lat")[e]
        if hb == 0.0 and ha == 1.0:
            out.append(Event(t, wheel, "stick", element))
        elif hb == 1.0 and ha == 0.0:
            out.append(Event(t, wheel, "breakaway", element))
        elif ha == 0.0 and sa != sb:
            out.append(Event(t, wheel, "reverse", element))
        elif e == stopped:
            out.append(Event(t, wheel, "roll", element))
    return out


_STATE_LABELS = ("x", "y", "psi", "phi1", "phi2", "xdot", "ydot", "Omega", "phi1dot", "phi2dot", "i1", "i2", "z", "zdot", "s")


def simulate(problem: Problem | str | os.PathLike, simulator: Simulator | None = None, progress=None,
             seed: int | None = None) -> SimulationResult:
    """Run a problem's voltage schedule, with its disturbances drawn from ``seed`` (default:
    the problem's ``seed``, else 0).

    ``problem`` is a :class:`gaussopt.problem.Problem`, or a problem file or the name of a
    shipped problem (:func:`gaussopt.problem.load_problem`). It needs ``voltages`` and
    ``simulation`` sections. The result keeps its rows in memory; it computes its
    reactions (:meth:`SimulationResult.reactions`) and saves itself to a folder
    (:meth:`SimulationResult.save`)."""
    if not isinstance(problem, Problem):
        problem = load_problem(problem)
    if problem.voltages is None or problem.simulation is None:
        raise ValueError(f"{problem.source}: the problem has no voltages/simulation section")
    used = _seed(problem, seed)
    sim = simulator if simulator is not None else make_simulator(problem, seed)[0]
    change = None
    if problem.disturbances is not None and problem.disturbances.payload is not None:
        _, _, change = realise(problem.disturbances, problem.robot, used)
    result = sim.run(
        problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
        name=problem.name, progress=progress, load_change=change,
    )
    result.simulator, result.problem, result.seed = sim, problem, used
    return result


def _seed(problem: Problem, seed: int | None) -> int:
    if seed is not None:
        return seed
    return problem.seed if problem.seed is not None else 0


def make_simulator(problem: Problem, seed: int | None = None) -> tuple[Simulator, LoadChange | None]:
    """The simulator for one realisation of a problem's disturbances (road and payload)."""
    robot, road, change = realise(problem.disturbances, problem.robot, _seed(problem, seed))
    path = problem.disturbances.moving_payload if problem.disturbances is not None else None
    return Simulator(robot, road=road, payload_path=path), change


