"""The outcome of a simulation: its rows as arrays and named columns, its events and
status, and the writer that streams rows to a run folder (``trajectory.csv``,
``reactions.csv``, ``summary.json``, the figures)."""

from __future__ import annotations

import contextlib
import math
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..problem.frozen import frozen
from ..model.graph import ModelKind
from ..output.atomic import OutputError, format_bytes
from ..output.json_file import write_json
from ..output.tables import TABLE_FORMATS, table_stream, threads_allowed
from ..problem.robot import PARAM_NAMES
from ..problem.specs import Problem, describe
from .disturbances import Road
from .peaks import PEAKS, PeakTracker  # noqa: F401  (PEAKS: the summary's keys, read from here too)
from .reactions import (
    PAYLOAD_COLUMNS, REACTION_COLUMNS, ROAD_REACTION_COLUMNS, energy_balance, reaction_columns,
    residual_rows,
)

TRAJECTORY_COLUMNS = (
    "t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2", "U1", "U2",
    "phi1dot", "phi2dot", "stuck1", "stuck2",
)
"""Columns of ``trajectory.csv`` (SI units, radians; ``stuck_k`` is 1 while wheel k is
held by static rolling friction)."""
ROAD_COLUMNS = ("s", "h", "z", "zdot")
"""Added with a road: distance travelled [m], road height [m], the body's vertical
displacement [m] and rate [m/s] (eq. 17)."""
SLIP_COLUMNS = ("v_slip_lat", "v_slip1", "v_slip2", "sliding1", "sliding2", "sliding_lat")
"""Added with wheel slip: slip velocities [m/s] and sliding states (1 while sliding)."""
PAYLOAD_POSITION_COLUMNS = ("payload_x1", "payload_y1")
"""Added with a moving payload: its position on the platform [m]."""


@frozen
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
    quantities: np.ndarray | None = field(default=None, repr=False, compare=False)
    """(n, row size): the row vectors of the reactions at the rows
    (:func:`gaussopt.model.loop.row_layout`: the step QP's multipliers, loads, constraint
    forces, powers and energies), as the simulation computed them; None for states that
    did not come from a simulation."""
    kind: ModelKind | None = field(default=None, repr=False, compare=False)
    """The kind of model that made it (for :meth:`save`: its compiled constraint residual)."""
    reaction_table: dict[str, np.ndarray] | None = field(default=None, repr=False, compare=False)
    """The columns of ``reactions.csv`` (:meth:`reactions`), computed on first use."""
    problem: Problem | None = field(default=None, repr=False, compare=False)
    """The problem it ran (for :meth:`save`)."""
    seed: int | None = None
    """The seed its disturbances were drawn from."""
    loop_rows: np.ndarray | None = field(default=None, repr=False, compare=False)
    """(n,) bool, of a run with the lean loop (``Simulator.run(rows_every=K)``): the rows
    whose peaks and constraint drift the loop accumulated (in ``loop_peaks`` and
    ``loop_drift`` of the run's last result); None otherwise."""
    loop_peaks: Any = field(default=None, repr=False, compare=False)
    """The :class:`PeakTracker` of the rows the lean loop counted (the run's last result)."""
    loop_drift: float | None = None
    """The largest |A(q) qdot| [m/s] of the rows the lean loop counted (the run's last result)."""

    @property
    def steps(self) -> int:
        """Time steps of the run (rows less one; the whole run's, also when the rows are thinned)."""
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
        """The last row's time [s], position [m], heading [rad], V [m/s], Omega [rad/s], wheel
        angles [rad] and currents [A], by name (empty for a run with no rows)."""
        c = self.columns()
        keys = ("t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2")
        return {k: float(c[k][-1]) for k in keys} if len(self.t) else {}

    def reactions(self) -> dict[str, np.ndarray]:
        """The reactions, loads, powers and energies at every row, as the columns of
        ``reactions.csv`` (:func:`gaussopt.simulation.reactions.reaction_columns` of the row
        vectors the simulation kept), computed once and kept."""
        if self.reaction_table is None:
            if self.quantities is None:
                raise ValueError("reactions(): the result has no row vectors (it did not come from a simulation)")
            self.reaction_table = reaction_columns(self.kind, self)
        return self.reaction_table

    def plot(self, outdir) -> list:
        """Write the standard plots (path, speeds, electrical) into ``outdir``."""
        from ..output.figures.run import plot_run  # matplotlib only when plotting

        return plot_run(self.columns(), outdir)

    def save(self, outdir: str | Path, plots: bool = True, fmt: str | None = None,
             every: int | None = None) -> list[Path]:
        """Write the run folder that ``gaussopt simulate --out`` writes (the
        ``trajectory`` and ``reactions`` tables as ``fmt``, csv or parquet, keeping every
        ``every``-th row; ``summary.json`` and, with ``plots``, the figures) and return
        the files written (default format and decimation: the problem's ``output``
        section, else csv and every row)."""
        if self.kind is None or self.problem is None:
            raise ValueError("save(): the result carries no problem (use gaussopt.simulate)")
        seed = self.seed if self.seed is not None else (self.problem.seed or 0)
        fmt, every = output_settings(self.problem, fmt, every)
        writer = RunWriter(self.problem, self.kind, outdir, seed, self.steps, plots=plots,
                           fmt=fmt, every=every)
        try:
            writer.add(self)
        except BaseException:
            writer.discard()
            raise
        info, files = writer.finish(self)
        if writer.error is not None or (info["status"] == "failed" and self.success):
            raise OutputError(info["message"])
        return files


def rows_at(result: SimulationResult, rows: np.ndarray) -> SimulationResult:
    """The rows of ``result`` at the positions ``rows`` (copies), with its other fields."""
    take = {}
    for name in ("t", "x", "U", "stuck", "sign", "energy", "xr", "slip", "slip_sign", "params", "rp", "quantities",
                 "loop_rows"):
        value = getattr(result, name)
        take[name] = None if value is None else value[rows]
    return replace(result, **take, reaction_table=None)


def constraint_drift(sim: Any, result: SimulationResult) -> float:
    """max over the rows of |A(q) qdot| (eq. 2) [m/s], each row with its own parameters
    (NaN if a row is not finite); :func:`gaussopt.simulation.reactions.residual_rows`."""
    n = len(result.t)
    if n == 0:
        return 0.0
    X = np.asarray(result.x, dtype=float)
    P = np.asarray(result.params, dtype=float) if result.params is not None else np.tile(sim.p, (n, 1))
    return float(np.abs(residual_rows(sim, X, P)).max())


def summary(problem: Problem, result: SimulationResult, sim: Any) -> dict:
    """The content of ``summary.json``."""
    return {
        "kind": "simulate",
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


# ---- what a run writes ------------------------------------------------------------------

FLAG_COLUMNS = frozenset({"stuck1", "stuck2", "sliding1", "sliding2", "sliding_lat"})
"""Integer columns (0 or 1) of the tables; the others are floats."""


ENERGY_WARNING = 1e-3
"""A run whose energy balance misses by more than this fraction of its largest energy term
(the energy put in, a loss, or the change of kinetic energy) is warned about: its step is
too coarse for it."""
COARSE_STEP = 0.5
"""A step dt over this fraction of the motors' electrical time constant L/R integrates the
currents' transients coarsely (RK4 on a time constant shorter than two steps)."""


def coarse_step(problem: Problem) -> str | None:
    """Why the problem's step dt is coarse for its motors (dt over :data:`COARSE_STEP` x
    L/R), as a clause, or None when it is not."""
    dt, tau = problem.simulation.dt, problem.robot.electrical_time_constant
    if dt > COARSE_STEP * tau:
        return f"it is {dt / tau:.3g} x the motors' electrical time constant L/R = {tau:.3g} s"
    return None


def run_warnings(problem: Problem, balance: dict[str, float]) -> list[str]:
    """What a finished run's numbers say against trusting them, one sentence each (empty
    for a sound run): the energy balance (a physical law the integration only keeps to its
    accuracy) missing by more than :data:`ENERGY_WARNING` of the energy that flowed, with
    the step's size against the motors' electrical time constant L/R when it is more than
    :data:`COARSE_STEP` of it (:func:`coarse_step`)."""
    if not balance:
        return []
    terms = [abs(v) for k, v in balance.items() if k not in ("residual", "relative_residual")]
    scale = max(terms) if terms else 0.0
    miss = abs(balance.get("residual", 0.0))
    if not (scale > 0.0 and math.isfinite(miss)) or miss <= ENERGY_WARNING * scale:
        return []
    dt = problem.simulation.dt
    why = coarse_step(problem) or "the run's fastest motions need a finer step"
    return [f"the energy balance misses by {miss:.3g} J, {100 * miss / scale:.2g} % of the largest energy term "
            f"(summary.json: energy_balance): the step dt = {dt:g} s is coarse for this run ({why}); "
            f"a smaller dt integrates it more closely"]


def table_columns(problem: Problem) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The columns of the ``trajectory`` and ``reactions`` tables a run of ``problem``
    writes, in order (:meth:`SimulationResult.columns`, :func:`reaction_columns`)."""
    dist = problem.disturbances
    traj = list(TRAJECTORY_COLUMNS)
    if dist is not None and dist.road is not None:
        traj += ROAD_COLUMNS
    if problem.robot.slip_friction > 0.0:
        traj += SLIP_COLUMNS
    moving = dist is not None and dist.moving_payload is not None
    if moving:
        traj += PAYLOAD_POSITION_COLUMNS
    road = dist is not None and dist.road is not None
    reac = list(REACTION_COLUMNS) + (list(ROAD_REACTION_COLUMNS) if road else []) + (list(PAYLOAD_COLUMNS) if moving else [])
    return tuple(traj), tuple(reac)


CELL_BYTES = {"csv": (20.0, 2.0), "parquet": (9.0, 1.0)}
"""Bytes per cell of a table (a float cell, a flag cell), separators and pages included,
for the size estimate (:func:`estimate_output`). CSV: a double in its shortest round-trip
form takes 1 to 24 characters; the shipped runs average 14 to 17 per float cell, so 20
errs on the large side (they write 0.83 to 0.86 of the estimate). Parquet: a double is 8
bytes and snappy hardly shrinks the changing columns of a 5 s run (the shipped runs write
0.65 to 0.9 of the estimate); a long run with steady stretches compresses 2 to 3 times."""


@frozen
class OutputEstimate:
    """How big a run's tables will be (:func:`estimate_output`)."""

    fmt: str
    """``csv`` or ``parquet``."""
    every: int
    """Every K-th row is written (and the last)."""
    steps: int
    """Time steps of the run."""
    rows: int
    """Rows of each table."""
    files: tuple[str, ...]
    """The table files, e.g. ``("trajectory.csv", "reactions.csv")``."""
    bytes: int
    """Estimated size of the tables together [bytes] (see :data:`CELL_BYTES`)."""

    def describe(self) -> str:
        """One line: rows, files and size, e.g. ``5,001 rows of trajectory.csv and
        reactions.csv, about 4.6 MB``."""
        kept = f" (every {self.every}th of {self.steps + 1:,})" if self.every > 1 else ""
        return f"{self.rows:,} rows{kept} of {' and '.join(self.files)}, about {format_bytes(self.bytes)}"


def rows_written(steps: int, every: int) -> int:
    """Rows of a table that keeps rows 0, K, 2K, ... and the last of ``steps + 1`` rows."""
    return steps // every + 1 + (1 if steps % every else 0)


def output_settings(problem: Problem, fmt: str | None = None, every: int | None = None) -> tuple[str, int]:
    """The table format and decimation of a run: the given ones, else the problem's
    ``output`` section, else ``csv`` and 1."""
    spec = getattr(problem, "output", None)
    if fmt is None:
        fmt = spec.format if spec is not None else "csv"
    if every is None:
        every = spec.every if spec is not None else 1
    if fmt not in TABLE_FORMATS:
        raise ValueError(f"output format: expected one of {', '.join(TABLE_FORMATS)}, got {fmt!r}")
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"output every: expected a positive integer, got {every!r}")
    return fmt, int(every)


def estimate_output(problem: Problem, fmt: str | None = None, every: int | None = None) -> OutputEstimate:
    """The size of the tables a run of ``problem`` writes (before running it): the rows
    kept, times the bytes of its columns (:data:`CELL_BYTES`)."""
    fmt, every = output_settings(problem, fmt, every)
    steps = int(describe(problem).get("steps") or 0)
    rows = rows_written(steps, every)
    traj, reac = table_columns(problem)
    per_float, per_flag = CELL_BYTES[fmt]
    row_bytes = sum(per_flag if c in FLAG_COLUMNS else per_float for c in (*traj, *reac))
    return OutputEstimate(fmt=fmt, every=every, steps=steps, rows=rows,
                          files=(f"trajectory.{fmt}", f"reactions.{fmt}"),
                          bytes=int(math.ceil(rows * row_bytes)))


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

    def add(self, columns: dict[str, np.ndarray], rows: np.ndarray | None = None, n: int | None = None) -> None:
        """Take a block of ``n`` rows, of which ``columns`` holds all, or (``rows``) those at
        the sorted positions ``rows`` in the block, which include every row it keeps and the
        last."""
        if rows is None:
            n = len(columns["t"])
            rows = np.arange(n)
        if n == 0:
            return
        idx = np.flatnonzero((self.seen + rows) % self.every == 0)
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


def _run_spectra(problem: Problem):
    """The run's :class:`gaussopt.simulation.run_spectra.RunSpectra`, or None without a
    ``spectra`` section."""
    if problem.spectra is None:
        return None
    from .run_spectra import RunSpectra

    return RunSpectra(problem, table_columns(problem)[1])


def _import_plotting() -> None:
    from ..output.figures import run  # noqa: F401  (matplotlib only when plotting)


TABLE_ROWS = 8192
"""Rows per append of a decimated run's tables (``every`` > 1: each block keeps a few)."""

TABLES = ("trajectory", "reactions")
"""The tables of a run folder."""

INCOMPLETE = (
    "the run has not finished writing its outputs: it is still running, or it was killed, "
    "or its disk filled up"
)
"""The message of the ``summary.json`` a run writes first, which the final one replaces."""


class RunWriter:
    """Writes a run's rows to its folder as they come, in blocks.

    First a ``summary.json`` that says ``"complete": false`` (replaced at the end, so a
    folder whose run was killed or whose disk filled up is marked incomplete). Then the
    ``trajectory`` and ``reactions`` tables, streamed (each to a hidden temporary file,
    renamed when complete; in the background with ``background``), as CSV or Parquet,
    keeping every ``every``-th row and the last. The peaks, the constraint drift, the
    energy balance and the rows for the figures are taken from every row. Then the figures
    and the final ``summary.json``.

    ``add(block)`` for each block of rows (a :class:`SimulationResult`); ``finish(result)``
    once with the run's status; ``discard()`` if the run raised. A table that cannot be
    written (a full disk) sets :attr:`error`; the run should then stop (``add`` ignores
    further blocks), and ``finish`` removes the tables and records the failure.
    """

    def __init__(self, problem: Problem, sim: Any, out: str | Path, seed: int, steps: int,
                 plots: bool = True, fmt: str = "csv", every: int = 1, background: bool = False,
                 figures: Any = None):
        self.problem, self.sim, self.seed, self.plots = problem, sim, seed, plots
        self.figures = figures
        """The process that draws the figures (:class:`gaussopt.output.figure_process.FigureProcess`),
        or None: they are drawn here."""
        self.fmt, self.every = output_settings(problem, fmt, every)
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.error: OutputError | None = None
        """The first failure to write a table, if any."""
        write_json(self.out / "summary.json", self._first_summary())
        self.traj = table_stream(self.out, "trajectory", self.fmt, background)
        try:
            self.reac = table_stream(self.out, "reactions", self.fmt, background)
        except BaseException:
            self.traj.discard()
            raise
        self.spectra = _run_spectra(problem)
        """The run's load spectra (:class:`gaussopt.simulation.run_spectra.RunSpectra`), fed
        every row, or None without a ``spectra`` section."""
        self.keep_t = RowKeeper(math.ceil((steps + 1) / PLOT_ROWS))
        self.keep_r = RowKeeper(steps + 2)  # its first and last rows (the energy balance)
        self.peaks = PeakTracker()
        self.drift = 0.0
        self.seen = 0
        self.written = 0
        self.tail: tuple[dict, dict] | None = None
        self.reaction_s = 0.0
        self.write_s = 0.0
        self._preload = None
        self._pending: list[tuple[dict, dict]] = []
        self._pending_rows = 0
        if plots and figures is None and threads_allowed():
            # matplotlib is imported while the run steps (its import waits for the GIL when
            # the run holds it, and runs when the run waits for the tables' writer threads)
            self._preload = threading.Thread(target=_import_plotting, name="import-matplotlib", daemon=True)
            self._preload.start()

    def _first_summary(self) -> dict:
        pb = self.problem
        return {
            "kind": "simulate", "name": pb.name, "source": pb.source, "problem": pb.raw, "derived": describe(pb),
            "success": False, "status": "incomplete", "message": INCOMPLETE, "complete": False,
            "seed": self.seed, "dt": pb.simulation.dt, "duration": pb.simulation.duration,
            "output": {"format": self.fmt, "every": self.every},
        }

    def add(self, block: SimulationResult) -> None:
        if self.error is not None:
            return
        n = len(block.t)
        t1 = time.perf_counter()
        rows = None
        if block.loop_rows is not None and n:
            self._add_lean(block, n, t1)
            return
        if self.every > 1 and n and self.spectra is None:
            # the tables of the rows kept (and the plots' and the last) only; load spectra count
            # every row, so a run with them takes every row's reactions
            rows = self._rows_needed(n)
            self.peaks.add_block(self.sim, block)
            sub = rows_at(block, rows)
            cols, rc = sub.columns(), reaction_columns(self.sim, sub)
        else:
            cols, rc = block.columns(), reaction_columns(self.sim, block)
            self.peaks.add(cols, rc)
        t2 = time.perf_counter()
        self.reaction_s += t2 - t1
        if self.spectra is not None:
            self.spectra.add(cols, rc)
        self.keep_t.add(cols, rows, n)
        self.keep_r.add(rc, rows, n)
        self.drift = float(np.max([self.drift, constraint_drift(self.sim, block)]))
        if rows is not None:
            idx = np.flatnonzero((self.seen + rows) % self.every == 0)
            last_kept = (self.seen + n - 1) % self.every == 0
            self.tail = None if last_kept else ({k: v[-1:] for k, v in cols.items()},
                                                {k: v[-1:] for k, v in rc.items()})
            cols = {k: v[idx] for k, v in cols.items()}
            rc = {k: v[idx] for k, v in rc.items()}
        self.seen += n
        if len(cols["t"]):
            self._append(cols, rc)
        self.write_s += time.perf_counter() - t2

    def _add_lean(self, block: SimulationResult, n: int, t1: float) -> None:
        """A block of a run with the lean loop: the peaks and the drift of the rows it did
        not count (theirs come with the run's result), and the tables of the rows kept,
        whose row vectors the run computed (every ``every``-th, and each block's last)."""
        own = np.flatnonzero(~block.loop_rows)
        if len(own):
            sub = rows_at(block, own)
            self.peaks.add_block(self.sim, sub)
            self.drift = float(np.max([self.drift, constraint_drift(self.sim, sub)]))
        rows = self._rows_needed(n)
        at = self.seen + rows
        with_reactions = rows[(at % self.every == 0) | (at % self.keep_r.every == 0) | (rows == n - 1)]
        cols = rows_at(block, rows).columns()
        rc = reaction_columns(self.sim, rows_at(block, with_reactions))
        t2 = time.perf_counter()
        self.reaction_s += t2 - t1
        self.keep_t.add(cols, rows, n)
        self.keep_r.add(rc, with_reactions, n)
        idx_t = np.flatnonzero(at % self.every == 0)
        idx_r = np.flatnonzero((self.seen + with_reactions) % self.every == 0)
        last_kept = (self.seen + n - 1) % self.every == 0
        self.tail = None if last_kept else ({k: v[-1:] for k, v in cols.items()}, {k: v[-1:] for k, v in rc.items()})
        self.seen += n
        if len(idx_t):
            self._append({k: v[idx_t] for k, v in cols.items()}, {k: v[idx_r] for k, v in rc.items()})
        self.write_s += time.perf_counter() - t2

    def _rows_needed(self, n: int) -> np.ndarray:
        """The positions in a block of n rows whose table rows are needed: those the
        tables keep, those the plots and the energy balance keep, and the last."""
        at = self.seen + np.arange(n)
        need = (at % self.every == 0) | (at % self.keep_t.every == 0) | (at % self.keep_r.every == 0)
        need[-1] = True
        return np.flatnonzero(need)

    def _append(self, cols: dict, rc: dict) -> None:
        """Write rows to both tables; a decimated run's few kept rows per block are gathered
        into appends of TABLE_ROWS rows (one Parquet row group each)."""
        if self.every > 1:
            self._pending.append((cols, rc))
            self._pending_rows += len(cols["t"])
            if self._pending_rows >= TABLE_ROWS:
                self._flush_pending()
            return
        self._write(cols, rc)

    def _flush_pending(self) -> None:
        pending, self._pending, self._pending_rows = self._pending, [], 0
        if pending and self.error is None:
            self._write(*({k: np.concatenate([p[j][k] for p in pending]) for k in pending[0][j]} for j in (0, 1)))

    def _write(self, cols: dict, rc: dict) -> None:
        try:
            self.traj.append(cols)
            self.reac.append(rc)
            self.written += len(cols["t"])
        except OutputError as err:
            self.error = err

    def discard(self) -> None:
        self.traj.discard()
        self.reac.discard()
        self._close_figures()

    def _close_figures(self) -> None:
        """End the figure process; figures it was drawing belong to a run whose tables
        failed (or that raised): they are waited for and removed."""
        if self.figures is not None:
            figures, self.figures = self.figures, None
            if figures.pending:
                with contextlib.suppress(OSError):
                    for path in figures.collect() or []:
                        path.unlink(missing_ok=True)
            figures.close()

    def _remove_tables(self, formats) -> None:
        for name in TABLES:
            for fmt in formats:
                (self.out / f"{name}.{fmt}").unlink(missing_ok=True)

    def _close_tables(self) -> list[Path]:
        if self.error is None and self.tail is not None:
            self._append(*self.tail)
            self.tail = None
        self._flush_pending()
        files = []
        if self.error is None:
            try:
                self.traj.seal_soon()  # both files made durable at once
                self.reac.seal_soon()
                files = [self.traj.close(), self.reac.close()]
            except OutputError as err:
                self.error = err
        if self.error is not None:
            self.discard()
            # what a previous run left under these names would not match this summary
            self._remove_tables(TABLE_FORMATS)
            return []
        self._remove_tables([f for f in TABLE_FORMATS if f != self.fmt])
        return files

    def _write_failure(self, err: OSError, consequence: str) -> str:
        """One line: the file that could not be written and why, the free space against
        what the tables need, and what became of the run."""
        if isinstance(err, OutputError):
            reason = str(err)
        else:
            reason = f"{self.out}: cannot write there ({err.strerror or err})"
        free = shutil.disk_usage(self.out).free if self.out.is_dir() else 0
        need = estimate_output(self.problem, self.fmt, self.every).bytes
        return (f"{reason}; {format_bytes(free)} free there, the tables need about "
                f"{format_bytes(need)}; {consequence}")

    def _submit_figures(self, result: SimulationResult, asked: Callable[[], bool]) -> bool:
        """Hand the figures to the figure process as soon as the rows are complete, so that
        they are drawn while the tables are closed; whether they were."""
        if self.figures is None or not self.plots or result.rows_total <= 1 or self.error is not None or asked():
            return False
        return self.figures.submit("run", columns=self.keep_t.columns(), outdir=self.out)

    def _draw(self, columns: dict[str, np.ndarray]) -> list[Path]:
        """The run's figures, by the figure process if there is one and it answers, else
        here."""
        if self.figures is not None:
            figures, self.figures = self.figures, None
            drawn = figures.draw("run", columns=columns, outdir=self.out)
            if drawn is not None:
                return drawn
        from ..output.figures.run import plot_run  # matplotlib only when plotting

        return plot_run(columns, self.out)

    def _write_spectra(self, info: dict, figures: bool) -> list[Path]:
        """The spectra's files, and ``info["spectra"]``; a run that ends before
        ``spectra.from`` (stopped early) gets a warning instead."""
        from ..fatigue import SpectraError

        try:
            spectra = self.spectra.finish()
        except SpectraError as err:
            info["warnings"].append(f"no load spectra: {err}")
            return []
        try:
            info["spectra"], files = self.spectra.write(self.out, spectra, figures)
        except OSError as err:
            info["success"], info["status"], info["complete"] = False, "failed", False
            info["message"] = self._write_failure(err, "the tables are complete, the load spectra are not")
            return []
        return files

    def finish(self, result: SimulationResult, setup_s: float = 0.0,
               stopped: Callable[[], bool] | None = None) -> tuple[dict, list[Path]]:
        """Close the tables, write the figures and ``summary.json``; return the summary and
        the files written.

        ``stopped`` says whether the run was asked to stop (a signal) meanwhile: the run is
        then recorded as interrupted (``"complete": false``) and the figures not drawn."""
        asked = stopped if stopped is not None else (lambda: False)
        t0 = time.perf_counter()
        drawing = self._submit_figures(result, asked)
        files = self._close_tables()
        write_s = self.write_s + time.perf_counter() - t0
        problem, keep_t, keep_r = self.problem, self.keep_t, self.keep_r
        info = summary(problem, result, self.sim)
        info["seed"] = self.seed
        info["steps"] = result.steps
        info["t_end"] = keep_t.last["t"] if keep_t.last else 0.0
        info["rows"] = self.written
        if keep_t.last:
            info["final_state"] = {k: keep_t.last[k] for k in ("t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2")}
        if result.loop_peaks is not None:  # the rows the lean loop counted
            self.peaks.merge(result.loop_peaks)
            self.drift = max(self.drift, result.loop_drift)
        info["max_constraint_residual"] = self.drift
        info["peaks"] = self.peaks.summary()
        if keep_r.first is not None and keep_r.last is not None and result.rows_total > 1:
            ends = {k: np.array([keep_r.first[k], keep_r.last[k]]) for k in keep_r.first}
            info["energy_balance"] = energy_balance(ends, result.load_energy)
        else:
            info["energy_balance"] = {}
        info["warnings"] = run_warnings(problem, info["energy_balance"])
        info["output"] = {"format": self.fmt, "every": self.every, "rows": self.written,
                          "files": [p.name for p in files],
                          "bytes": int(sum(p.stat().st_size for p in files))}
        info["timings_s"] = {"setup": setup_s, "stepping": result.wall_time_s - self.reaction_s - self.write_s,
                             "reactions": self.reaction_s, "writing": write_s}
        if self.error is not None:
            info["success"], info["status"], info["complete"] = False, "failed", False
            info["message"] = self._write_failure(
                self.error, f"the run stopped at t = {info['t_end']:.6g} s and its tables were removed")
            info["rows"] = info["output"]["rows"] = 0
        if self.spectra is not None and self.error is None:
            t1 = time.perf_counter()
            files += self._write_spectra(info, self.plots and result.rows_total > 1 and not asked())
            info["timings_s"]["spectra"] = time.perf_counter() - t1
        if self.plots and result.rows_total > 1 and self.error is None and (drawing or not asked()):
            t1 = time.perf_counter()
            try:
                files += self._draw(keep_t.columns())
            except OSError as err:
                info["success"], info["status"], info["complete"] = False, "failed", False
                info["message"] = self._write_failure(err, "the tables are complete, the figures are not")
            info["timings_s"]["plots"] = time.perf_counter() - t1
        self._close_figures()
        while True:  # a signal during the write below is recorded too: then once more
            seen = asked()
            if seen and info["status"] == "completed":
                info["success"], info["status"], info["complete"] = False, "interrupted", False
                info["message"] = (f"interrupted by the user while the outputs were written "
                                   f"(all {result.steps} steps were computed)")
            try:
                path = write_json(self.out / "summary.json", info)
            except OSError as err:
                info["success"], info["complete"] = False, False
                before = f" (before that: {info['message']})" if info["status"] == "failed" and info["message"] else ""
                info["status"] = "failed"
                info["message"] = self._write_failure(
                    err, f"the summary.json there is the one written first, which says \"complete\": false{before}")
                break
            if asked() == seen:
                files.append(path)
                break
        return info, files
