"""The outcome of a simulation: its rows as arrays and named columns, its events and
status, and the writer that streams rows to a run folder (``trajectory.csv``,
``reactions.csv``, ``summary.json``, the figures)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..output.files import CsvStream, write_json
from ..problem.robot import PARAM_NAMES
from ..problem.specs import Problem, describe
from .disturbances import Road
from .reactions import energy_balance, reaction_columns

TRAJECTORY_COLUMNS = (
    "t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2", "U1", "U2",
    "phi1dot", "phi2dot", "stuck1", "stuck2",
)
"""Columns of ``trajectory.csv`` (SI units, radians; ``stuck_k`` is 1 while wheel k is
held by static rolling friction)."""


@dataclass(frozen=True)
class Event:
    t: float
    """Time [s]."""
    wheel: int
    """1 or 2 (0 for the axle's lateral contact)."""
    kind: str
    """``stick`` (it stops and is held), ``reverse`` (it stops and moves the other way),
    ``breakaway`` (a held element starts to move)."""
    element: str = "spin"
    """``spin`` (rolling friction of the wheel), ``long`` (its longitudinal contact) or
    ``lat`` (the axle's lateral contact), the last two only with wheel slip."""


@dataclass
class SimulationResult:
    """The outcome of :func:`simulate`.

    ``t`` (n,) [s]; ``x`` (n, 12) states; ``xr`` (n, 3) road states (z, z', s); ``U`` (n, 2)
    the voltages in force from each ``t``; ``stuck`` (n, 2) bool; ``sign`` (n, 2) the
    friction sign s_k of each wheel (the direction it rolls in, or last rolled in);
    ``slip`` (n, 3) bool, the contacts (long1, long2, lat) that slide; ``slip_sign`` (n, 3);
    ``params`` (n, NP) the parameter vector in force (it changes when a load lands);
    ``energy`` (n, 6) [J] the energies of :attr:`gaussopt.model.Model.power_slip`
    accumulated from t = 0. Rows after a failure are not included.
    """

    name: str
    t: np.ndarray
    x: np.ndarray
    U: np.ndarray
    stuck: np.ndarray
    sign: np.ndarray
    energy: np.ndarray
    xr: np.ndarray | None = None
    slip: np.ndarray | None = None
    slip_sign: np.ndarray | None = None
    params: np.ndarray | None = None
    road: Road | None = None
    success: bool = True
    status: str = "completed"
    message: str = ""
    wall_time_s: float = 0.0
    events: list[Event] = field(default_factory=list)
    slip_model: bool = False
    load_energy: float = 0.0
    """Kinetic energy [J] added at once by a load change (negative: lost in a drop)."""
    rows_total: int = 0
    """Rows the run produced (more than ``len(t)`` when they were streamed in blocks)."""
    rp: np.ndarray | None = None
    """(n, 6): the moving payload's (r, r', r'') in the platform frame, if there is one."""
    simulator: Any = field(default=None, repr=False, compare=False)
    """The :class:`gaussopt.simulation.simulator.Simulator` that made it (for
    :meth:`reactions` and :meth:`save`); set by :func:`gaussopt.simulation.simulate`."""
    problem: Problem | None = field(default=None, repr=False, compare=False)
    """The problem it ran (for :meth:`save`)."""
    seed: int | None = None
    """The seed its disturbances were drawn from."""

    @property
    def steps(self) -> int:
        return max(max(self.rows_total, len(self.t)) - 1, 0)

    def __repr__(self) -> str:
        t_end = float(self.t[-1]) if len(self.t) else 0.0
        return (f"SimulationResult(name={self.name!r}, success={self.success}, status={self.status!r}, "
                f"steps={self.steps}, t_end={t_end:g} s, events={len(self.events)})")

    def columns(self) -> dict[str, np.ndarray]:
        """The trajectory as named columns (see :data:`TRAJECTORY_COLUMNS`; with a road also
        ``s, h, z, zdot``; with wheel slip the slip velocities and states)."""
        x = self.x + 0.0  # no negative zeros in the output
        psi = x[:, 2]
        c, sn = np.cos(psi), np.sin(psi)
        V = x[:, 5] * c + x[:, 6] * sn
        out = {
            "t": self.t, "x": x[:, 0], "y": x[:, 1], "psi": psi, "V": V, "Omega": x[:, 7],
            "phi1": x[:, 3], "phi2": x[:, 4], "i1": x[:, 10], "i2": x[:, 11],
            "U1": self.U[:, 0], "U2": self.U[:, 1],
            "phi1dot": x[:, 8], "phi2dot": x[:, 9],
            "stuck1": self.stuck[:, 0].astype(int), "stuck2": self.stuck[:, 1].astype(int),
        }
        if self.road is not None and self.xr is not None:
            xr = self.xr + 0.0
            out["s"] = xr[:, 2]
            out["h"] = self.road.height(xr[:, 2])
            out["z"] = xr[:, 0]
            out["zdot"] = xr[:, 1]
        if self.slip_model and self.slip is not None and self.params is not None:
            l = self.params[:, PARAM_NAMES.index("l")]
            r = self.params[:, PARAM_NAMES.index("r")]
            lat = -sn * x[:, 5] + c * x[:, 6]
            out["v_slip_lat"] = lat + 0.0
            out["v_slip1"] = V + l * x[:, 7] - r * x[:, 8] + 0.0
            out["v_slip2"] = V - l * x[:, 7] - r * x[:, 9] + 0.0
            out["sliding1"] = self.slip[:, 0].astype(int)
            out["sliding2"] = self.slip[:, 1].astype(int)
            out["sliding_lat"] = self.slip[:, 2].astype(int)
        if self.rp is not None:
            out["payload_x1"] = self.rp[:, 0] + 0.0
            out["payload_y1"] = self.rp[:, 1] + 0.0
        return out

    def final_state(self) -> dict[str, float]:
        c = self.columns()
        keys = ("t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2")
        return {k: float(c[k][-1]) for k in keys} if len(self.t) else {}

    def reactions(self) -> dict[str, np.ndarray]:
        """The reactions, loads, powers and energies at every row, as the columns of
        ``reactions.csv`` (:func:`gaussopt.simulation.reactions.reaction_columns`)."""
        if self.simulator is None:
            raise ValueError("reactions(): the result carries no simulator (use gaussopt.simulate)")
        return reaction_columns(self.simulator, self)

    def plot(self, outdir) -> list:
        """Write the standard plots (path, speeds, electrical) into ``outdir``."""
        from ..output import plotting  # matplotlib only when plotting

        return plotting.plot_run(self.columns(), outdir)

    def save(self, outdir: str | Path, plots: bool = True) -> list[Path]:
        """Write the run folder that ``gaussopt simulate --out`` writes (``trajectory.csv``,
        ``reactions.csv``, ``summary.json`` and, with ``plots``, the figures) and return
        the files written."""
        if self.simulator is None or self.problem is None:
            raise ValueError("save(): the result carries no problem and simulator (use gaussopt.simulate)")
        seed = self.seed if self.seed is not None else (self.problem.seed or 0)
        writer = RunWriter(self.problem, self.simulator, outdir, seed, self.steps, plots=plots)
        try:
            writer.add(self)
        except BaseException:
            writer.discard()
            raise
        return writer.finish(self)[1]


def constraint_drift(sim: Any, result: SimulationResult) -> float:
    """max over the rows of |A(q) qdot| (eq. 2) [m/s]."""
    if len(result.t) == 0:
        return 0.0
    n = len(result.t)
    res = sim.model.constraint_residual.map(n)(result.x.T, np.tile(sim.p[:, None], (1, n)))
    return float(np.abs(np.array(res)).max())


def summary(problem: Problem, result: SimulationResult, sim: Any) -> dict:
    """The content of ``summary.json``."""
    return {
        "name": problem.name,
        "source": problem.source,
        "problem": problem.raw,
        "derived": describe(problem),
        "success": result.success,
        "status": result.status,
        "message": result.message,
        "complete": result.status == "completed",
        "rows": max(result.rows_total, len(result.t)),
        "steps": result.steps,
        "dt": problem.simulation.dt,
        "duration": problem.simulation.duration,
        "t_end": float(result.t[-1]) if len(result.t) else 0.0,
        "wall_time_s": result.wall_time_s,
        "final_state": result.final_state(),
        "max_constraint_residual": constraint_drift(sim, result),
        "events": [{"t": float(e.t), "wheel": e.wheel, "kind": e.kind, "element": e.element}
                   for e in result.events],
    }


PLOT_ROWS = 20000
"""At most this many rows (evenly subsampled) are kept for the plots."""


class RowKeeper:
    """Every k-th row of a stream of blocks (and the last one), for plots and summaries."""

    def __init__(self, every: int):
        self.every = max(every, 1)
        self.parts: dict[str, list[np.ndarray]] = {}
        self.first: dict[str, float] | None = None
        self.last: dict[str, float] | None = None
        self.seen = 0

    def add(self, columns: dict[str, np.ndarray]) -> None:
        n = len(columns["t"])
        if n == 0:
            return
        idx = np.flatnonzero((self.seen + np.arange(n)) % self.every == 0)
        for k, v in columns.items():
            self.parts.setdefault(k, []).append(np.asarray(v)[idx])
        if self.first is None:
            self.first = {k: float(v[0]) for k, v in columns.items()}
        self.last = {k: float(v[-1]) for k, v in columns.items()}
        self.seen += n

    def columns(self) -> dict[str, np.ndarray]:
        out = {k: np.concatenate(v) for k, v in self.parts.items()}
        if self.last is not None and len(out.get("t", [])) and out["t"][-1] != self.last["t"]:
            out = {k: np.append(v, self.last[k]) for k, v in out.items()}
        return out


class RunWriter:
    """Writes a run's rows to its folder as they come, in blocks: ``trajectory.csv`` and
    ``reactions.csv`` streamed (each to a hidden temporary file, renamed when complete),
    every k-th row kept for the figures, then ``summary.json`` and the figures.

    ``add(block)`` for each block of rows (a :class:`SimulationResult`); ``finish(result)``
    once with the run's status; ``discard()`` if the run raised.
    """

    def __init__(self, problem: Problem, sim: Any, out: str | Path, seed: int, steps: int,
                 plots: bool = True):
        self.problem, self.sim, self.seed, self.plots = problem, sim, seed, plots
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.traj = CsvStream(self.out / "trajectory.csv")
        self.reac = CsvStream(self.out / "reactions.csv")
        self.keep_t = RowKeeper(math.ceil((steps + 1) / PLOT_ROWS))
        self.keep_r = RowKeeper(math.ceil((steps + 1) / PLOT_ROWS))
        self.drift = 0.0
        self.reaction_s = 0.0

    def add(self, block: SimulationResult) -> None:
        cols = block.columns()
        self.traj.append(cols)
        t1 = time.perf_counter()
        rc = reaction_columns(self.sim, block)
        self.reaction_s += time.perf_counter() - t1
        self.reac.append(rc)
        self.keep_t.add(cols)
        self.keep_r.add(rc)
        self.drift = max(self.drift, constraint_drift(self.sim, block))

    def discard(self) -> None:
        self.traj.discard()
        self.reac.discard()

    def finish(self, result: SimulationResult, setup_s: float = 0.0) -> tuple[dict, list[Path]]:
        """Close the tables, write the figures and ``summary.json``; return the summary and
        the files written."""
        files = [self.traj.close(), self.reac.close()]
        problem, keep_t, keep_r = self.problem, self.keep_t, self.keep_r
        info = summary(problem, result, self.sim)
        info["seed"] = self.seed
        info["steps"] = result.steps
        info["t_end"] = keep_t.last["t"] if keep_t.last else 0.0
        if keep_t.last:
            info["final_state"] = {k: keep_t.last[k] for k in ("t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2")}
        info["max_constraint_residual"] = self.drift
        if keep_r.first is not None and keep_r.last is not None and result.rows_total > 1:
            ends = {k: np.array([keep_r.first[k], keep_r.last[k]]) for k in keep_r.first}
            info["energy_balance"] = energy_balance(ends, result.load_energy)
        else:
            info["energy_balance"] = {}
        info["timings_s"] = {"setup": setup_s, "stepping": result.wall_time_s - self.reaction_s,
                             "reactions": self.reaction_s}
        if self.plots and result.rows_total > 1:
            t1 = time.perf_counter()
            from ..output import plotting  # matplotlib only when plotting

            files += plotting.plot_run(keep_t.columns(), self.out)
            info["timings_s"]["plots"] = time.perf_counter() - t1
        files.append(write_json(self.out / "summary.json", info))
        return info, files
