"""The start that every realisation of an ensemble shares, computed once per process.

The realisations of an ensemble differ only in their road (the payloads and the robot are
the problem's, the same in every one). Until the robot reaches the first bump, the road
under it is flat to rounding, and every realisation takes the same first steps: the start
from rest on the event path (the friction state decided by the conic QP, the breakaway
located by root finding), up to the first step of the compiled loop. That stretch is
computed once per process on the *reference road*, the realisations' road with its heights
set to zero (a table road: the table itself), and a realisation resumes from its end when
the stretch is provably its own (:func:`shares_start`):

- the robot, its load change and its payload path are the reference's;
- over the distances the stretch read (its rows' range of s, widened by twice the largest
  step's travel, as the stages reach, and by one piece on each side), the realisation's road
  makes a suspension force below one rounding unit of the robot's weight,
  ``c max|h| + alpha max|h'| max|V| <= 2**-53 W`` (eq. 17, with the bounds of each piece's
  polynomial), so the normal loads are the same to the last bit and the body's heave differs
  by less than ``2**-53 W / c`` (a table road: the same table, the same bits);
- the stretch took fewer steps than a block of rows holds, and less than the whole run.

Otherwise the run is computed from its start (a *fallback*). The stretch is the same bytes in
every process (it depends on the problem alone), so the numbers of a run do not depend on the
worker that ran it. A resumed run is a :class:`ResumedRun`: the reference run's state at the
end of the stretch, carried over to the realisation's simulator (its road windows made again,
over the same breakpoints, from the realisation's road).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..model.cache import process_cache
from ..problem.specs import Problem
from .disturbances import LoadChange, SampledRoad, TableRoad
from .runloop import Run
from .simulator import Simulator, initial_vector

START_STEPS = 64
"""Most steps of the event path that a shared start takes."""
ROUNDING = 2.0**-53
"""The unit of rounding of a double."""


@dataclass
class SharedStart:
    """A reference run stopped at the end of the stretch that realisations share."""

    run: Run
    """The reference run after its stretch (never changed: runs resume from copies)."""
    sim: Simulator
    """The reference simulator (the reference road)."""
    change: LoadChange | None
    s_lo: float
    """The distances the stretch read: [s_lo, s_hi] [m]."""
    s_hi: float
    v_max: float
    """A bound of |V| in the stretch [m/s]."""
    weight: float
    """The robot's weight [N]."""


def reference_road(road):
    """The road of the reference run: a sampled road's samples set to zero (its spacing and
    extent kept), a table road itself, no road None."""
    if road is None or isinstance(road, TableRoad):
        return road
    if isinstance(road, SampledRoad):
        return SampledRoad(road.ds, road.n_samples, lambda a, b: np.zeros(b - a))
    raise TypeError(f"no reference for a road of type {type(road).__name__}")


def _run(sim: Simulator, problem: Problem, change: LoadChange | None, block_rows: int, **kw) -> Run:
    spec = problem.simulation
    return Run(sim, initial_vector(problem.initial, sim.robot), problem.voltages, spec.duration, spec.dt,
               name=problem.name, load_change=change, block_rows=block_rows, **kw)


def _stretch(sim: Simulator, problem: Problem, change, block_rows: int, steps: int | None) -> tuple[Run, int]:
    """The reference run after its start and ``steps`` single steps, and that count (None:
    the steps before its first compiled chunk, at most :data:`START_STEPS`; the run is then
    past them)."""
    run = _run(sim, problem, change, block_rows, on_block=lambda block: None)
    run.start()
    most = min(START_STEPS, run.nsteps - 1, run.rows.capacity - 2) if steps is None else steps
    while run.k < most:
        k0 = run.k
        run.step()
        if run.k != k0 + 1:  # a compiled chunk: the stretch ended before it
            return run, k0
    return run, run.k


def make_shared_start(problem: Problem, sim: Simulator, change: LoadChange | None,
                      block_rows: int) -> SharedStart | None:
    """The shared start of a problem's realisations (``sim`` and ``change``: one of them),
    or None when there is none (a controller's problem, a road without a reference, a
    stretch that fails)."""
    try:
        road = reference_road(sim.road)
    except TypeError:
        return None
    ref = Simulator(sim.robot, road=road, payload_path=sim.payload_path)
    ref.qp = sim.qp
    try:
        steps = _stretch(ref, problem, change, block_rows, None)[1]
        run, done = _stretch(ref, problem, change, block_rows, steps)
    except Exception:  # noqa: BLE001 - a stretch that fails: each run fails on its own, with its message
        return None
    if done != steps or run.k != steps or run.rows.total != run.rows.n:  # (no block handed over)
        return None
    rows = run.rows
    s = rows.xr[: rows.n, 2]
    x = rows.x[: rows.n]
    if not np.isfinite(s).all() or not np.isfinite(x).all():
        return None
    travel = float(np.max(np.abs(np.diff(s)))) if len(s) > 1 else 0.0
    v = np.abs(np.cos(x[:, 2]) * x[:, 5] + np.sin(x[:, 2]) * x[:, 6])
    v_max = 2.0 * float(v.max()) + travel / problem.simulation.dt  # (within a step too)
    return SharedStart(run, ref, change, float(s.min()) - 2 * travel, float(s.max()) + 2 * travel, v_max,
                       float(sum(sim.robot.static_loads())))


def _piece_bounds(road: SampledRoad, s_lo: float, s_hi: float) -> tuple[float, float]:
    """Bounds of |h| [m] and |h'| [-] of a sampled road over [s_lo, s_hi], from its pieces'
    polynomials (one more piece on each side)."""
    j0 = math.floor(s_lo / road.ds) - 1
    j1 = math.floor(s_hi / road.ds) + 1
    a = np.abs(road.pieces(j0, j1 - j0 + 1)[:, 1:])  # (n, 6): |a_0| ... |a_5|
    t = road.ds ** np.arange(6)
    h = a @ t
    dh = a[:, 1:] @ (np.arange(1, 6) * t[:5])
    return float(h.max()), float(dh.max())


def shares_start(start: SharedStart, sim: Simulator, change: LoadChange | None) -> bool:
    """Whether a realisation (its simulator and load change) may resume from the shared
    start: see the module docstring."""
    ref = start.sim
    if sim.robot != ref.robot or change != start.change or sim.payload_path is not ref.payload_path:
        return False
    road = sim.road
    if road is None or ref.road is None:
        return road is None and ref.road is None
    if isinstance(road, TableRoad):
        return (isinstance(ref.road, TableRoad) and np.array_equal(road.s, ref.road.s)
                and np.array_equal(road.h, ref.road.h))
    if not isinstance(road, SampledRoad) or road.ds != ref.road.ds or road.n_samples != ref.road.n_samples:
        return False
    h, dh = _piece_bounds(road, start.s_lo, start.s_hi)
    robot = sim.robot
    force = robot.suspension_stiffness * h + robot.suspension_damping * dh * start.v_max
    return bool(force <= ROUNDING * start.weight)


def _copied(value):
    """A copy of a run's attribute that the resumed run may change without changing the
    reference: arrays and containers copied, numbers, strings and frozen dataclasses kept,
    anything else deep-copied."""
    if value is None or isinstance(value, (bool, int, float, str, np.generic)):
        return value
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, (tuple, list)):
        return type(value)(_copied(v) for v in value)
    if isinstance(value, dict):
        return {k: _copied(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and value.__dataclass_params__.frozen:
        return value
    return copy.deepcopy(value)


class ResumedRun(Run):
    """A run that resumes from a shared start: the reference run's state at the end of
    its stretch (its rows, friction state, energies, events, step count), on the
    realisation's simulator. It takes the rest of the run as any run does."""

    KEPT = frozenset({"state", "rows", "wall0", "on_block", "should_stop", "progress", "controller", "block_views",
                      "load_change", "pending_load"})
    """Attributes of the new run itself, not copied from the reference."""

    def __init__(self, start: SharedStart, sim: Simulator, problem: Problem, change: LoadChange | None,
                 block_rows: int, **kw):
        super().__init__(sim, initial_vector(problem.initial, sim.robot), problem.voltages,
                         problem.simulation.duration, problem.simulation.dt, name=problem.name,
                         load_change=change, block_rows=block_rows, **kw)
        ref = start.run
        for name, value in vars(ref).items():
            if name not in self.KEPT:
                setattr(self, name, _copied(value))
        if ref.pending_load is None:
            self.pending_load = None
        robot = sim.robot if ref.state.robot is ref.state.sim.robot else change.robot
        self.state = ref.state.carried_to(sim, robot)
        src, dst = ref.rows, self.rows
        if src.capacity != dst.capacity:
            raise ValueError("a shared start of another block size")
        for name, value in vars(src).items():
            if isinstance(value, np.ndarray):
                k = min(src.n + 1, len(value))
                getattr(dst, name)[:k] = value[:k]
            elif name != "capacity":
                setattr(dst, name, _copied(value))

    def start(self) -> None:
        """Nothing: the start is the shared one, in place."""


_STARTS: dict = process_cache("shared_start.starts")
KEPT_STARTS = 4
"""Shared starts kept per process, the most recent (each holds a run's rows, a few MB)."""


def run_realisation_rows(problem: Problem, sim: Simulator, change: LoadChange | None, key, block_rows: int,
                         share: bool = True, **kw):
    """Simulate a realisation (as ``sim.run``, with ``on_block`` and ``should_stop`` in
    ``kw``), resuming from the shared start of the problem (cached per process under
    ``key``) where it is the realisation's own; (result, whether it resumed)."""
    if share and problem.simulation is not None and problem.voltages is not None:
        key = (key, block_rows)
        if key not in _STARTS:
            while len(_STARTS) >= KEPT_STARTS:
                _STARTS.pop(next(iter(_STARTS)))
            _STARTS[key] = make_shared_start(problem, sim, change, block_rows)
        start = _STARTS[key]
        if start is not None and shares_start(start, sim, change):
            n = start.run.nsteps + 1
            if (n if kw.get("on_block") is None else min(block_rows, n)) == start.run.rows.capacity:
                return ResumedRun(start, sim, problem, change, block_rows, **kw).execute(), True
    return _run(sim, problem, change, block_rows, **kw).execute(), False
