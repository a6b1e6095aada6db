"""The replay of an optimisation in the exact simulator, and the reactions on its grid.

:func:`replay` runs the optimised voltages in :class:`gaussopt.simulation.simulator.Simulator`
(stick and breakaway included) from the problem's initial state and compares the motion
with the collocation trajectory at the grid's instants; :func:`grid_reactions` gives the
constraint reactions at the grid's rows.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from ..problem.specs import Problem
from ..simulation.reactions import reaction_columns
from ..simulation.result import PLOT_ROWS, RowKeeper, SimulationResult
from ..simulation.simulator import Simulator
from .dynamics import STATE_NAMES, ReducedDynamics
from .result import OptimizeResult, Replay

REPLAY_DT = 1e-3
"""Time step of the replay in the exact simulator [s]."""
REPLAY_KEPT_ROWS = 200_000
"""A replay of at most this many rows (200 s at 1 ms) keeps them all; a longer one is
streamed (:func:`replay`): about 0.45 kB a row, so 90 MB at most."""
REPLAY_BLOCK_ROWS = 8192
"""Rows per block of a streamed replay."""


def replay(simulator: Simulator, problem: Problem, result: OptimizeResult, dt: float = REPLAY_DT,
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
    run = dict(name=problem.name, should_stop=should_stop)
    steps = math.ceil(result.duration / dt - 1e-9)
    if steps + 1 <= REPLAY_KEPT_ROWS:
        res = simulator.run(problem.initial, result.schedule(), result.duration, dt, **run)
        c = sampled = res.columns()
    else:
        keeper, brackets = RowKeeper(math.ceil((steps + 1) / PLOT_ROWS)), GridBrackets(g["t"])

        def add(block: SimulationResult) -> None:
            cols = block.columns()
            keeper.add(cols)
            brackets.add(cols)

        res = simulator.run(problem.initial, result.schedule(), result.duration, dt,
                            on_block=add, block_rows=REPLAY_BLOCK_ROWS, **run)
        c, sampled = keeper.columns(), brackets.columns()
    interrupted = res.status == "interrupted"
    kept = res if steps + 1 <= REPLAY_KEPT_ROWS else None
    if len(sampled.get("t", [])) < 2 or sampled["t"][-1] < g["t"][-1] - 1e-9:
        return Replay(False, res.message or "replay incomplete", math.inf, math.inf, c,
                      np.array([]), np.array([]), time.perf_counter() - t0, kept, interrupted)
    xs, ys, ps = hermite_sample(sampled, g["t"])
    dp = np.hypot(xs - g["x"], ys - g["y"])
    dpsi = np.abs(ps - g["psi"])
    miss = np.hypot(xs - g["x_ref"], ys - g["y_ref"])
    return Replay(res.success, res.message, float(dp.max()), float(dpsi.max()), c, dp, dpsi,
                  time.perf_counter() - t0, kept, interrupted, miss)


def grid_reactions(simulator: Simulator, dyn: ReducedDynamics, result: OptimizeResult,
                   eps: float) -> dict[str, np.ndarray]:
    """The constraint reactions (eq. 18-19), loads and powers at the rows of the
    collocation grid, from the model's report Function at the collocation states.

    Each row's state is the reduced state (x, y, psi, V, Omega, i1, i2) and the wheel
    angles mapped to the simulator's state by eq. 4 (:attr:`ReducedDynamics.full_state`),
    with the voltages at that point and the friction sign the optimiser uses,
    tanh(phi_k' / eps) (``eps`` [rad/s]: the ``friction_smoothing``; no wheel is held). The
    columns are those of a simulation's ``reactions.csv`` (:func:`gaussopt.simulation.reactions.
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
    x = np.array(dyn.full_state.map(n)(z, phi)).T  # (n, 12)
    sim = simulator
    block = SimulationResult(
        name=result.name, t=np.asarray(g["t"], dtype=float), x=x,
        U=np.column_stack([g["U1"], g["U2"]]), stuck=np.zeros((n, 2), dtype=bool),
        sign=np.tanh(x[:, 8:10] / eps),
        energy=np.full((n, 6), math.nan), xr=np.zeros((n, 3)), slip=np.zeros((n, 3), dtype=bool),
        slip_sign=np.zeros((n, 3)), params=np.tile(sim.p, (n, 1)),
    )
    cols = reaction_columns(sim, block)
    return {k: v for k, v in cols.items() if k not in GRID_REACTIONS_LEFT_OUT}


GRID_REACTIONS_LEFT_OUT = ("stuck1", "stuck2", "E_el", "E_cu", "E_road", "E_fric", "E_slip")
"""Columns of a simulation's ``reactions.csv`` that the collocation grid's has not (see
:func:`grid_reactions`)."""


class GridBrackets:
    """The rows of a streamed run that :func:`hermite_sample` reads for the instants ``t``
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


def hermite_sample(c: dict[str, np.ndarray], t: np.ndarray):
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
