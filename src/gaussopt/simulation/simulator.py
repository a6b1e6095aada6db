"""Time stepping: the Gauss step QP at every RK4 stage, with exact stick and breakaway.

The state is ``x = (q, qdot, i1, i2)`` (12,) with ``q = (x, y, psi, phi1, phi2)``. Each
output step of length ``dt`` is integrated by classical RK4 whose stage accelerations are
the KKT solution of the step QP (:mod:`gaussopt.model`), followed by a projection of the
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

A :class:`Simulator` is the static part: the model's Functions (compiled, loaded from the
cache), the robot's parameter vector, the road and the payload's path. It holds nothing of
a run: each run makes its own state (:class:`gaussopt.simulation.stepping.RunState`: the
parameters in force, the road windows) and loop (:class:`gaussopt.simulation.runloop.Run`),
and throws them away after it. The events have their module
(:mod:`gaussopt.simulation.events`).
"""

from __future__ import annotations

import os
from typing import Callable

import numpy as np

from ..model.cache import get_model, process_cache
from ..model.calls import shared
from ..model.compiled import compiled_by_source
from ..model.graph import ROAD_WINDOW, Model, ModelKind
from ..model.state import full_state
from ..model.loop import row_function
from ..model.qp import GaussQP
from ..problem.files import load_problem
from ..problem.robot import Robot
from ..problem.specs import InitialState, Problem, VoltageSchedule
from .disturbances import LoadChange, Road, realise
from .events import MAX_SPLITS, SimulationError
from .result import SimulationResult
from .runloop import Run
from .steploop import StepLoop, compiled_chunk
from .stepping import RunState

__all__ = ["FLAT_TABLE", "EventCalls", "SimulationError", "Simulator", "event_calls", "initial_vector",
           "make_simulator", "simulate"]

def initial_vector(init: InitialState, robot: Robot) -> np.ndarray:
    """The state (12,) of an initial condition given by (V, Omega): qdot = H(q) (V, Omega)
    (eq. 3-4), so the rolling constraints hold exactly."""
    z = np.array([init.x, init.y, init.psi, init.V, init.Omega, init.i1, init.i2], dtype=float)
    return full_state(z, np.array([init.phi1, init.phi2]), robot.wheels.half_track, robot.wheels.radius)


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

    The static part of a simulation (see the module docstring): a run changes nothing in
    it. The model's CasADi graph is built only when something needs it: the compiled step
    loop and the event path's Functions are loaded from the compile cache by the model's
    kind and the source that builds them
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
        self._qp = qp
        self._compile_events = compile_events
        self._calls: EventCalls | None = None
        self.p = robot.vector()
        """The robot's parameter vector."""
        self.N = np.array(robot.static_loads()[:2])
        """Static normal loads [N] (the loads in force follow the road)."""
        self.bound = robot.rolling_friction * self.N
        self.has_friction = robot.rolling_friction > 0.0
        self.slip_model = robot.slip_friction > 0.0
        self._chunk: StepLoop = compiled_chunk(self.kind, self.p, lambda: self.model)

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
            ev = self.calls
            self._qp = GaussQP.of_functions(self.kind, ev.functions["kkt"], ev.functions["qp_slip"])
        return self._qp

    @qp.setter
    def qp(self, qp: GaussQP) -> None:
        self._qp = qp

    @property
    def calls(self) -> EventCalls:
        """The event path's Functions (:func:`event_calls`), loaded on first use."""
        if self._calls is None:
            self._calls = event_calls(self.kind, lambda: self.model, self._compile_events)
        return self._calls

    def loop_for(self, robot: Robot, p: np.ndarray, lean: bool = False) -> StepLoop:
        """The compiled step loop of a robot in force (its parameter vector ``p``): this
        simulator's for its own robot, else the one of p's parameter tests; ``lean``: the
        lean loop where the model has one (:func:`gaussopt.simulation.steploop.compiled_chunk`)."""
        if robot is self.robot and not lean:
            return self._chunk
        return compiled_chunk(self.kind, p, lambda: self.model, lean=lean)

    def new_run(self, dt: float = 1e-3) -> RunState:
        """A fresh run state (:class:`gaussopt.simulation.stepping.RunState`) of this
        simulator: the robot's parameters, no road window yet."""
        return RunState(self, dt)

    # ---- one state, outside a run -----------------------------------------------------
    def loads(self, x, xr, t: float = 0.0) -> np.ndarray:
        """Normal loads (N1, N2) [N] at a state (static without a road)."""
        return self.new_run().loads(x, xr, t)

    def row_vector(self, x, xr, U, mode, t: float, p: np.ndarray | None = None,
                   rp: np.ndarray | None = None) -> np.ndarray:
        """The row vector of the reactions at a row, from the KKT solve there
        (:meth:`gaussopt.simulation.stepping.RunState.row_vector`)."""
        return self.new_run().row_vector(x, xr, U, mode, t, p, rp)

    def decide(self, x, xr, mode, forced=(), t: float = 0.0):
        """The friction state at a state, from the conic QP
        (:meth:`gaussopt.simulation.events.FrictionEvents.decide`)."""
        return self.new_run().decide(x, xr, mode, forced, t)

    def advance(self, x, xr, U, h, mode, t0, events, splits: int = MAX_SPLITS):
        """One interval of the event path from a state
        (:meth:`gaussopt.simulation.events.FrictionEvents.advance`)."""
        return self.new_run().advance(x, xr, U, h, mode, t0, events, splits)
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
        rows_every: int = 0,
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

        ``rows_every`` K > 0 (a flat model, with ``on_block``): the row vectors of the
        reactions are needed only at every K-th row and at each block's last; the compiled
        loop then accumulates the peaks and the constraint drift of every row instead
        (the result's ``loop_peaks`` and ``loop_drift``, for the rows that ``loop_rows``
        marks in each block) and leaves the other rows' row vectors NaN. Its blocks are then
        views of the run's buffers, valid during the ``on_block`` call (copy what you keep).
        """
        return Run(self, initial_vector(initial, self.robot), schedule, duration, dt, name=name, progress=progress,
                   load_change=load_change, on_block=on_block, block_rows=block_rows, should_stop=should_stop,
                   controller=controller, control_steps=control_steps, rows_every=rows_every).execute()


def simulate(problem: Problem | str | os.PathLike, simulator: Simulator | None = None, progress=None,
             seed: int | None = None) -> SimulationResult:
    """Run a problem's voltage schedule, with its disturbances drawn from ``seed`` (default:
    the problem's ``seed``, else 0).

    ``problem`` is a :class:`gaussopt.problem.Problem`, or a problem file or the name of a
    shipped problem (:func:`gaussopt.problem.load_problem`). It needs ``voltages`` and
    ``simulation`` sections. The result keeps its rows in memory, with the row vectors of
    its reactions (:meth:`SimulationResult.reactions`), and saves itself to a folder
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
    result.problem, result.seed = problem, used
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


