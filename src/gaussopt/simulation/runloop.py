"""One run of the simulator: the loop over its output steps, on the compiled fast path where
no wheel is stuck and nothing slides and on the event path elsewhere; the rows it keeps
(:class:`Rows`, handed over in blocks), the watch for divergence (:class:`Watch`) and the
closed-loop hook (a controller called every ``control_steps`` steps).

A :class:`Run` is made by :meth:`gaussopt.simulation.simulator.Simulator.run` and thrown away
after it; what it changes (the parameters of a load change, the road windows) lives in its
:class:`gaussopt.simulation.stepping.RunState`.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from ..model.graph import NPOWER
from ..model.loop import ACC_SIZE, PEAK_NAMES, row_size
from ..model.qp import QPError
from ..problem.robot import Robot
from ..problem.specs import VoltageSchedule
from .disturbances import LoadChange
from .events import SimulationError, transitions
from .peaks import PeakTracker
from .result import Event, SimulationResult
from .steploop import CHUNK, tiled
from .stepping import RunState

STATE_LABELS = ("x", "y", "psi", "phi1", "phi2", "xdot", "ydot", "Omega", "phi1dot", "phi2dot", "i1", "i2", "z", "zdot", "s")


class Run:
    """One run from the state ``x0`` (12,) (see :meth:`gaussopt.simulation.simulator.Simulator.run`
    for the other arguments): :meth:`execute` steps it and returns its result.
    ``block_views``: the blocks handed to ``on_block`` are views of the run's buffers, valid
    during the call only (for a caller that reads each block there and keeps nothing of it)."""

    def __init__(self, sim, x0: np.ndarray, schedule: VoltageSchedule, duration: float, dt: float,
                 name: str = "run", progress: Callable[[float], None] | None = None,
                 load_change: LoadChange | None = None, on_block: Callable[[SimulationResult], None] | None = None,
                 block_rows: int = 8192, should_stop: Callable[[], bool] | None = None,
                 controller: Callable[[float, np.ndarray, np.ndarray], VoltageSchedule] | None = None,
                 control_steps: int = 0, rows_every: int = 0, block_views: bool = False):
        if controller is not None and control_steps < 1:
            raise ValueError("run: a controller needs control_steps >= 1")
        self.wall0 = time.perf_counter()
        self.state = st = RunState(sim, dt, lean=rows_every > 0)
        self.name, self.progress, self.on_block, self.should_stop = name, progress, on_block, should_stop
        self.controller, self.control_steps, self.load_change = controller, control_steps, load_change
        self.duration, self.dt, self.tol = duration, dt, 1e-9 * dt
        nsteps = int(round(duration / dt))
        if abs(nsteps * dt - duration) > 1e-9 * max(duration, 1.0):
            nsteps = int(math.ceil(duration / dt))
        self.nsteps = nsteps
        self.events: list[Event] = []
        self.rows = Rows(nsteps + 1 if on_block is None else min(block_rows, nsteps + 1), len(st.p),
                         row_size(sim.kind.payload), st.payload_path is not None, lean=st.chunk.lean)
        self.lean = st.chunk.lean
        """The lean loop: row vectors only at every ``rows_every``-th row and at each block's
        last (:meth:`fill_rows`); the peaks and the constraint drift of the rows the loop
        starts its steps from accumulated in the loop (:attr:`peaks`, :attr:`drift`)."""
        self.rows_every = max(int(rows_every), 1)
        self.block_views = block_views or self.lean
        """The blocks handed over are views of the rows' buffers, valid during the
        ``on_block`` call (a lean loop's always are), not copies."""
        self.peaks = PeakTracker() if self.lean else None
        self.drift = 0.0
        self.x = np.array(x0, dtype=float)
        self.xr = np.zeros(3)
        sg = np.concatenate([np.where(self.x[8:10] >= 0, 1.0, -1.0), np.ones(3)])
        self.mode = (np.array([0.0, 0.0, 1.0, 1.0, 1.0]), sg)
        self.E = np.zeros(NPOWER)
        self.set_schedule(schedule)
        self.watch = Watch(st.robot, schedule, dt)
        self.u_seen = self.watch.u_max
        self.k = 0
        self.next_report = 0
        self.pending_load = load_change if (load_change is not None and load_change.time < duration) else None

    # ---- the schedule, the controller and the rows ----------------------------------------
    def set_schedule(self, schedule: VoltageSchedule) -> None:
        """The schedule in force, its breakpoints, the steps they split and the nudge of
        right-continuous knots."""
        dt, tol, nsteps = self.dt, self.tol, self.nsteps
        breaks = list(schedule.breakpoints())
        lc = self.load_change
        if lc is not None and 0.0 < lc.time < self.duration:
            breaks.append(lc.time)
        self.breaks = np.array(sorted(breaks), dtype=float)
        # steps with a switch strictly inside must be split: slow path
        split = set()
        for tb in self.breaks:
            j = int(math.floor(tb / dt))
            if 0 <= j < nsteps and j * dt + tol < tb < (j + 1) * dt - tol:
                split.add(j)
        self.split_steps = np.array(sorted(split), dtype=int)
        self.nudge = 0.0 if schedule.hold == "linear" else tol  # right-continuous switches
        self.schedule = schedule

    def new_watch(self) -> None:
        self.watch = Watch(self.state.robot, self.schedule, self.dt, self.u_seen)
        self.u_seen = self.watch.u_max

    def control(self, k: int) -> None:
        """At a control instant: the controller's schedule from k dt on."""
        if self.controller is None or k % self.control_steps or k >= self.nsteps:
            return
        self.set_schedule(self.controller(k * self.dt, self.x.copy(), self.xr.copy()))
        self.new_watch()

    def emit(self, final: bool = False) -> None:
        """Hand the full blocks over (and, ``final``, the rest)."""
        rows, on_block = self.rows, self.on_block
        if on_block is None:
            return
        def handed(count: int) -> None:
            self.fill_rows(count, True)
            # (a lean loop's blocks are views, read during the call: most rows are skipped)
            on_block(rows.block(self.state, self.name, self.events, copy=not self.block_views, n=count))

        rows.flush(handed, self.lean)
        if final and rows.n:
            handed(rows.n)
            rows.clear()

    def fill_rows(self, n: int, last: bool = False, every: bool = False) -> None:
        """A lean loop's row vectors of the first n rows held that need one: every
        ``rows_every``-th row of the run and (``last``: the last of a block) the n-th, or
        (``every``: before a load change, whose loop is another) all (from the loop's own
        expressions, :class:`gaussopt.simulation.steploop.RowBatch`)."""
        rows = self.rows
        if not self.lean or n == 0:
            return
        g = rows.total - rows.n + np.arange(n)
        need = (g % self.rows_every == 0) | every
        need[-1] |= last
        need &= ~rows.known[:n]
        idx = np.flatnonzero(need)
        if len(idx):
            st = self.state
            st.chunk.rows.fill(rows.q, idx, rows.x, rows.xr, rows.U, rows.rp, rows.par, rows.sgn,
                               np.concatenate([st.grid, st.heights]), self.dt)
            rows.known[idx] = True

    def loop_peaks(self, acc: np.ndarray, tj: np.ndarray) -> None:
        """Take a lean loop's accumulator (:data:`gaussopt.model.loop.ACC_SIZE`) after a
        chunk whose step i starts at time tj[i]."""
        for k, key in enumerate(PEAK_NAMES):
            if acc[2 + 2 * k] >= 0.0:
                self.peaks.offer(key, float(acc[2 + 2 * k]), float(tj[int(acc[3 + 2 * k])]))
        if acc[-1] >= 0.0:
            self.drift = max(self.drift, float(acc[-1]))

    def settle(self) -> None:
        """The row vector of the last row, if the loop left it to the next step (which does
        not start from it), from the KKT solve at the row."""
        rows, j = self.rows, self.rows.n - 1
        if j >= 0 and not rows.have[j]:
            mode_j = (rows.held[j], rows.sgn[j])
            rows.q[j] = self.state.row_vector(rows.x[j], rows.xr[j], rows.U[j], mode_j, rows.t[j], rows.par[j])
            rows.have[j] = rows.known[j] = rows.own[j] = True
            self.emit()

    def record(self, t_row: float) -> None:
        """A row of the event path at t_row, with its row vector from the KKT solve."""
        st = self.state
        U_row = self.schedule.at(t_row + self.nudge)
        self.rows.add(t_row, self.x, self.xr, self.mode, st.p, U_row, self.E, st.rp(t_row),
                      st.row_vector(self.x, self.xr, U_row, self.mode, t_row))
        self.emit()

    def report(self) -> None:
        k, nsteps = self.k, self.nsteps
        if self.progress is not None and (k >= self.next_report or k == nsteps):
            self.progress(k / nsteps)
            self.next_report = k + max(nsteps // 50, 1)

    def apply_load(self, t: float) -> None:
        """The pending load change at t: the new parameters, the velocity jump of a drop and
        the friction state it leaves."""
        self.settle()
        self.fill_rows(self.rows.n, every=True)  # by the loop of the parameters they were made with
        self.x = self.state.load_change(self.x, self.pending_load, t)
        self.mode = self.state.decide(self.x, self.xr, self.mode, t=t)
        self.new_watch()
        self.pending_load = None

    # ---- the steps ----------------------------------------------------------------------
    def execute(self) -> SimulationResult:
        """Step the run to its end (or its failure or interruption); its result."""
        success, status, message = True, "completed", ""
        try:
            self.start()
            while self.k < self.nsteps:
                self.step()
        except SimulationError as exc:
            success, status, message = False, "failed", str(exc)
        except QPError as exc:  # (its message has no time: the run's step says when)
            success, status = False, "failed"
            message = (f"t = {self.k * self.dt:.6g} s: {exc}; likely cause: dt = {self.dt:g} s is coarse for the "
                       "friction events here (the step QP decides them); reduce dt")
        except KeyboardInterrupt:
            success, status, message = False, "interrupted", "interrupted by the user"
        finally:
            self.settle_last()
        return self.finish(success, status, message)

    def start(self) -> None:
        st = self.state
        self.mode = st.decide(self.x, self.xr, self.mode)
        self.events.extend(transitions(0.0, (np.array([0.0, 0.0, 1, 1, 1]), self.mode[1]), self.mode))
        self.control(0)
        self.record(0.0)

    def step(self) -> None:
        """From step k on: a chunk of the compiled loop where it may go, else one step of
        the event path."""
        if self.should_stop is not None and self.should_stop():
            raise KeyboardInterrupt
        k, dt, tol = self.k, self.dt, self.tol
        if self.pending_load is not None and self.pending_load.time <= k * dt + tol:
            self.apply_load(k * dt)
        limit = self.nsteps
        if self.pending_load is not None:
            limit = min(limit, int(math.floor((self.pending_load.time + tol) / dt)))
        if self.controller is not None:
            limit = min(limit, (k // self.control_steps + 1) * self.control_steps)
        m = min(self.state.fast_steps(k, self.nsteps, self.split_steps, self.mode[0]), max(limit - k, 0))
        if m > 0 and self.chunk(m):
            return
        self.slow_step()

    def chunk(self, m: int) -> bool:
        """CHUNK steps (SHORT for m <= SHORT) by the compiled loop, written straight into the
        rows from rows.n on; the first of them that are valid (at most m) are kept. Whether the run goes on with the
        loop (False: the next step is the event path's)."""
        st, rows, dt, k = self.state, self.rows, self.dt, self.k
        x, xr, mode = self.x, self.xr, self.mode
        loop, j = st.chunk, rows.n
        n = loop.steps(m)  # CHUNK, or SHORT for a short stretch
        tj = loop.voltages(self.schedule, k, dt, self.nudge, self.tol, n)
        if st.payload_path is not None:
            loop.rp3[:n] = st.rp3_many(tj[:n], dt)
        if st.road is None:
            grid, heights, win, fresh = st.grid, st.heights, None, False
        else:
            win, fresh = st.loop_window(x, xr)
            grid, heights = win.grid, win.pieces
        if loop.lean:  # step 0 starts from row j - 1: counted unless it is counted already
            prev, Q = None, None
            loop.acc[:] = -1.0
            loop.acc[0], loop.acc[1] = 0.0, 1.0 if (j == 0 or rows.have[j - 1]) else 0.0
        else:
            prev = rows.q[j - 1].copy() if j > 0 and rows.have[j - 1] else None
            Q = rows.q_from_prev[j:j + n]  # the row vector of step i's start, row j - 1 + i
        loop.run(x, xr, self.E, st.p, grid, heights, mode[1][:2], dt, rows.x[j:j + n],
                 rows.xr[j:j + n], rows.energy[j:j + n], Q)
        if prev is not None:  # row j - 1 has its own (from the event path)
            rows.q[j - 1] = prev
        elif j > 0 and not rows.have[j - 1]:  # row j - 1's is step 0's (a lean loop: counted)
            rows.have[j - 1] = True
            rows.known[j - 1] = not loop.lean
        Xc = rows.x[j:j + m]
        ok = st.accepted(x, Xc, mode[1][:2])
        ok = min(ok, self.watch.first_bad(Xc[:ok]))
        road_cut = False
        if win is not None:  # steps whose stages stay in the window, away from kinks
            in_window, off_kinks = st.road_accepted(xr, rows.xr[j:j + ok], win)
            road_cut = in_window < min(ok, off_kinks)
            ok = min(ok, in_window, off_kinks)
        if loop.lean:  # the rows of steps 0 ... ok (the last kept row is step ok's start)
            self.loop_peaks(loop.accs[min(ok, n - 1)], tj)
        if ok:
            self.x, self.xr, self.E = Xc[ok - 1].copy(), rows.xr[j + ok - 1].copy(), rows.energy[j + ok - 1].copy()
            if self.controller is not None and (k + ok) % self.control_steps == 0:
                self.control(k + ok)  # before the row is kept: its U is the new one's
                loop.U[ok] = self.schedule.at(tj[ok] + self.nudge)
            rp = st.rp_many(tj[1:ok + 1]) if st.payload_path is not None else None
            rows.commit(tj[1:ok + 1], loop.U[1:ok + 1], mode, st.p, rp, ok < n, not loop.lean)
            self.emit()
            self.k += ok
            self.report()
        if ok == m:
            return True
        if road_cut and (ok or not fresh):  # the window moves with the robot
            st.drop_loop_window()
            return True
        return False

    def slow_step(self) -> None:
        """One step on the event path: switches and friction events located exactly."""
        self.settle()
        st, dt, tol = self.state, self.dt, self.tol
        t0, t1 = self.k * dt, (self.k + 1) * dt
        inner = self.breaks[(self.breaks > t0 + tol) & (self.breaks < t1 - tol)]
        cuts = [t0, *inner.tolist(), t1]
        for a, b in zip(cuts[:-1], cuts[1:]):
            if self.pending_load is not None and abs(a - self.pending_load.time) <= tol:
                self.fill_rows(self.rows.n, every=True)
                self.x = st.load_change(self.x, self.pending_load, a)
                self.mode = st.decide(self.x, self.xr, self.mode, t=a)
                self.new_watch()
                self.pending_load = None
            U = (np.array(self.schedule.at(a + self.nudge), dtype=float),
                 np.array(self.schedule.slope(a + tol), dtype=float))
            self.x, self.xr, self.mode, dE = st.advance(self.x, self.xr, U, b - a, self.mode, a, self.events)
            self.E += dE
        self.watch.check(t1, self.x, self.xr)
        self.k += 1
        self.control(self.k)
        self.record(t1)
        self.report()

    def settle_last(self) -> None:
        """The row vector of the last row kept, whatever ended the run."""
        rows = self.rows
        if rows.n and not rows.have[rows.n - 1]:
            j = rows.n - 1
            rows.q[j] = self.state.row_vector(rows.x[j], rows.xr[j], rows.U[j], (rows.held[j], rows.sgn[j]),
                                              rows.t[j], rows.par[j])
            rows.have[j] = rows.known[j] = rows.own[j] = True

    def finish(self, success: bool, status: str, message: str) -> SimulationResult:
        """The result: all rows, or (blocks handed over) the last block's, with the run's
        status, events and totals."""
        rows = self.rows
        self.emit()
        self.fill_rows(rows.n, True)
        total = rows.total
        # all rows (the buffer is not reused: views), or the last (partial) block
        last = rows.block(self.state, self.name, self.events, copy=self.on_block is not None)
        self.emit(final=True)
        last.success, last.status, last.message = success, status, message
        last.wall_time_s = time.perf_counter() - self.wall0
        last.events = self.events
        last.slip_model = self.state.slip_model
        last.load_energy = self.state.load_energy
        last.rows_total = total
        if self.lean:
            last.loop_peaks, last.loop_drift = self.peaks, self.drift
        return last


class Watch:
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
            bad = [n for n, v in zip(STATE_LABELS, full) if not np.isfinite(v)]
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


class Rows:
    """The rows of a run, kept in preallocated arrays of a fixed capacity.

    The arrays have CHUNK rows more than the capacity: the compiled step loop writes its
    states, road states and energies straight into ``x[n:n + CHUNK]``, ``xr[...]`` and
    ``energy[...]``, and the row vectors at its steps' starts into ``q[n - 1:n - 1 + CHUNK]``
    (``q`` has one row more in front, for the start of a block); :meth:`commit` then keeps
    the leading rows that are valid. ``have[j]`` says whether row j's row vector is known
    (the last row that the loop made gets it from the step that starts from it); with a
    lean loop, whether its peaks are counted (by the loop, or from its own row vector).
    ``known[j]``: its row vector is in ``q``; ``own[j]``: it was computed at the row alone
    (the event path's rows, the loop's rows before an event), not by the loop."""

    def __init__(self, capacity: int, npar: int, nrow: int, payload: bool = False, lean: bool = False):
        self.capacity = capacity
        self.lean = lean
        """Rows of a lean loop: the row vectors not known are NaN (each is set back to NaN
        once its block is handed over)."""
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
        if lean:
            self.q_from_prev.fill(np.nan)
        self.have = np.zeros(size, dtype=bool)
        self.known = np.zeros(size, dtype=bool)
        self.own = np.zeros(size, dtype=bool)
        if not payload:
            self.rp = None
        self.n = 0
        self.total = 0

    def add(self, t, x, xr, mode, p, U, E, rp, q) -> None:
        j = self.n
        self.t[j], self.x[j], self.xr[j], self.U[j] = t, x, xr, U
        self.held[j], self.sgn[j], self.par[j], self.energy[j] = mode[0], mode[1], p, E
        self.q[j], self.have[j], self.known[j], self.own[j] = q, True, True, True
        if self.rp is not None:
            self.rp[j] = rp
        self.n += 1
        self.total += 1

    def commit(self, t, U, mode, p, rp, last_known: bool, rows: bool = True) -> None:
        """Keep ``len(t)`` rows from ``n`` on whose x, xr, energy and row vectors (but the
        last's, unless ``last_known``) are already in place, with their times, voltages,
        friction state, parameters (and payload states); without ``rows`` (a lean loop)
        their row vectors are not in place, and ``last_known`` says whether the last row's
        peaks are counted."""
        j, c = self.n, len(t)
        self.t[j : j + c], self.U[j : j + c] = t, U
        held, sgn, par = tiled(mode[0], mode[1], p)
        self.held[j : j + c], self.sgn[j : j + c], self.par[j : j + c] = held[:c], sgn[:c], par[:c]
        self.have[j : j + c - 1] = True
        self.have[j + c - 1] = last_known
        self.known[j : j + c - 1] = rows
        self.known[j + c - 1] = rows and last_known
        self.own[j : j + c] = False
        if self.rp is not None:
            self.rp[j : j + c] = rp
        self.n += c
        self.total += c

    def flush(self, emit, whole: bool = False) -> None:
        """Hand over full blocks (``emit(count)`` takes the first ``count`` rows) whose row
        vectors are all known, moving the rows after them to the front. ``whole`` (a
        capacity above CHUNK): once a chunk more would not fit, the rows held are handed
        over as one block (but the last, if its row vector is not known yet), so that
        hardly a row is moved."""
        cap = self.capacity
        if whole and cap > CHUNK and self.n > cap - CHUNK and self.n > 1:
            count = self.n if self.have[self.n - 1] else self.n - 1
            emit(count)
            self._forget(count)
            rest = self.n - count
            for a in self._arrays():
                a[:rest] = a[count : self.n]
            self.n = rest
        while self.n > cap or (self.n == cap and self.have[cap - 1]):
            emit(cap)
            self._forget(cap)
            rest = self.n - cap
            for a in self._arrays():
                a[:rest] = a[cap : self.n]
            self.n = rest

    def _forget(self, count: int) -> None:
        """A lean loop's row vectors of the first count rows, handed over, back to NaN."""
        if self.lean:
            self.q[np.flatnonzero(self.known[:count])] = np.nan

    def _arrays(self):
        out = [self.t, self.x, self.xr, self.U, self.held, self.sgn, self.par, self.energy, self.q, self.have,
               self.known, self.own]
        return out + ([self.rp] if self.rp is not None else [])

    def clear(self) -> None:
        self.n = 0

    def block(self, state: RunState, name: str, events, copy: bool = True, n: int | None = None) -> SimulationResult:
        """The first n rows held (all by default), as a result (copies, or views when the
        buffer is not reused)."""
        n = self.n if n is None else n
        c = (lambda a: a.copy()) if copy else (lambda a: a)  # noqa: E731
        return SimulationResult(
            name=name, t=c(self.t[:n]), x=c(self.x[:n]), U=c(self.U[:n]),
            stuck=self.held[:n, :2] > 0, sign=c(self.sgn[:n, :2]), energy=c(self.energy[:n]),
            xr=c(self.xr[:n]), slip=self.held[:n, 2:] == 0, slip_sign=c(self.sgn[:n, 2:]),
            params=c(self.par[:n]), road=state.road, events=list(events), slip_model=state.slip_model,
            rows_total=self.total - (self.n - n), rp=c(self.rp[:n]) if self.rp is not None else None,
            quantities=c(self.q[:n]),
            kind=state.sim.kind, loop_rows=None if state.chunk.rows is None else ~self.own[:n],
        )

