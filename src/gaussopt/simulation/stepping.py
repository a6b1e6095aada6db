"""The state of one run that is not the robot's state vector: the parameter vector in force
(a load change makes a new one), the friction flags it implies, its compiled loop, the road
windows that move with the robot and the table piece that a step reads; and the steps,
loads, bounds and forces at a state that the run and its events read.

A :class:`RunState` is made for each run (:meth:`gaussopt.simulation.simulator.Simulator.run`)
and thrown away after it; the simulator it reads (its model's Functions, the robot, the
road, the payload's path) holds nothing of a run.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.graph import ROAD_WINDOW
from ..model.loop import LOOP_WINDOW
from ..problem.robot import Robot
from .disturbances import LoadChange, RoadWindow, TableRoad
from .events import FrictionEvents, SimulationError
from .steploop import CHUNK


class RunState(FrictionEvents):
    """One run's state beside the robot's state vector (see the module docstring).

    Parameters
    ----------
    sim : gaussopt.simulation.simulator.Simulator
        The static part: the model's Functions (``calls``), the step QP, the robot, the road
        and the payload's path.
    dt : float
        The run's output step [s] (the reach of the compiled loop's road window).
    lean : bool
        Step with the lean loop where there is one (a flat model: peaks accumulated in the
        loop, row vectors only at the rows asked for).
    """

    def __init__(self, sim, dt: float = 1e-3, lean: bool = False):
        self.sim = sim
        self._ev = sim.calls
        self.road = sim.road
        self.grid, self.heights = sim.grid, sim.heights
        self.payload_path = sim.payload_path
        self._table = sim.road if isinstance(sim.road, TableRoad) else None
        self._win: RoadWindow | None = None
        """The road window of the event path's steps (a sampled road)."""
        self._loop_win: RoadWindow | None = None
        """The road window of the compiled loop."""
        self._lock: int | None = None
        """The table piece that the event path's steps read, between two kinks."""
        self._dt = dt
        self.lean = lean
        self.load_energy = 0.0
        """Kinetic energy [J] added at once by a load change (negative: lost in a drop)."""
        self.set_robot(sim.robot)

    @property
    def qp(self):
        """The step QP with friction bounds (the simulator's)."""
        return self.sim.qp

    def set_robot(self, robot: Robot) -> None:
        """The robot in force from now on: its parameter vector, friction flags and loop."""
        self.robot = robot
        self.p = robot.vector()
        self.has_friction = robot.rolling_friction > 0.0
        self.slip_model = robot.slip_friction > 0.0
        self.chunk = self.sim.loop_for(robot, self.p, self.lean)

    def carried_to(self, sim, robot: Robot) -> RunState:
        """This run state on another simulator (``robot``: its robot in force, equal to
        this one's), whose road is this one's where the run has been: the same parameters,
        table piece and load energy, and the road windows over the same breakpoints, made
        from the other road (the ensembles' shared start,
        :mod:`gaussopt.simulation.shared_start`)."""
        new = RunState(sim, self._dt)
        if robot is not sim.robot:
            new.set_robot(robot)
        new.load_energy, new._lock = self.load_energy, self._lock
        for name in ("_win", "_loop_win"):
            win = getattr(self, name)
            if win is not None and sim.road is not self.road:
                win = sim.road.same_window(win)
            setattr(new, name, win)
        return new

    # ---- low-level pieces -------------------------------------------------------------
    def rp(self, t: float) -> np.ndarray:
        """The moving payload's (r, r', r'') at t (zeros without one)."""
        return np.zeros(6) if self.payload_path is None else np.asarray(self.payload_path(t), dtype=float)

    def rp_many(self, ts: np.ndarray) -> np.ndarray:
        if self.payload_path is None:
            return np.zeros((len(ts), 6))
        return np.array([self.rp(t) for t in ts])

    def rp3_many(self, ts: np.ndarray, h: float) -> np.ndarray:
        """(len(ts), 18): :meth:`rp3` at each time."""
        if self.payload_path is None:
            return np.zeros((len(ts), 18))
        return np.array([self.rp3(t, h) for t in ts])

    def rp3(self, t: float, h: float) -> np.ndarray:
        if self.payload_path is None:
            return np.zeros(18)
        return np.concatenate([self.rp(t), self.rp(t + 0.5 * h), self.rp(t + h)])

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

    def loop_window(self, x, xr) -> tuple[RoadWindow, bool]:
        """The compiled loop's road window at the state, and whether it is new: made anew
        (7/8 of it ahead of the robot) when the robot is within one step's travel of
        its edge, or when the run dropped it."""
        s = xr[2]
        w = self._loop_win
        reach = 4.0 * abs(x[5]) + 4.0 * abs(x[6])  # [m/s]: a bound of |V| with a margin
        if w is not None and w.holds(s - reach * self._dt, s + reach * self._dt):
            return w, False
        V = math.cos(x[2]) * x[5] + math.sin(x[2]) * x[6]
        self._loop_win = self.road.window(s, LOOP_WINDOW, 0.875 if V >= 0 else 0.125)
        return self._loop_win, True

    def drop_loop_window(self) -> None:
        """Make the loop's road window anew at the next chunk (the robot left it)."""
        self._loop_win = None

    def road_accepted(self, xr, XRc, win: RoadWindow) -> tuple[int, int]:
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
            return self._ev.loads(x, xr, self.p, self._piece(xr[2]), self.rp(t))[0]
        return self._ev.loads(x, xr, self.p, self.grid, self.heights, self.rp(t))[0]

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
            self.rp3(t, h),
        )
        if self.road is not None and self._table is None:  # (a table's step reads one piece)
            s0, s1 = xr[2], xrn[2]
            d = 2.0 * abs(s1 - s0)  # the stages' reach, as in road_accepted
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
        _, lam, lam_f, _, _ = self._ev.kkt_slip(x, self.p, N, held[:2], sg[:2], 1 - held[2:], sg[2:], self.rp(t))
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
        rp = self.rp(t) if rp is None else rp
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

    def fast_steps(self, k, nsteps, split_steps, held):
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

    def accepted(self, x, Xc, s):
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

    def load_change(self, x, change: LoadChange, t: float = 0.0) -> np.ndarray:
        """Switch to the robot with the payload; with ``drop``, the velocity jump of a
        plastic impact by the impulsive Gauss principle: Mbar' qd+ = Mbar qd- along the
        motions the constraints allow (qd = H(q) pi, eq. 3)."""
        old_p = self.p
        rp = self.rp(t)
        T_before = float(self._ev.energy_rp(x, old_p, rp)[0][0])
        self.set_robot(change.robot)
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
