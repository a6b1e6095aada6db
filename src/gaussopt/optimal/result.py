"""The outcome of a voltage optimisation: the collocation trajectory, the voltage knots,
IPOPT's status and the replay in the exact simulator; it saves itself to a folder."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..output.json_file import write_json
from ..output.tables import write_csv
from ..problem.specs import OptimizeSettings, VoltageSchedule


class OptimizeError(RuntimeError):
    """The optimiser could not be set up or run (not an IPOPT failure, which is reported in
    the result)."""


@dataclass
class Replay:
    """The optimised voltages run through the exact simulator."""

    success: bool
    message: str
    max_position_deviation_m: float
    max_heading_deviation_rad: float
    columns: dict[str, np.ndarray]
    """The simulator's columns (every REPLAY_DT; of a streamed replay, at most PLOT_ROWS
    evenly spaced rows and the last: see :func:`gaussopt.optimal.replay.replay`)."""
    position_deviation: np.ndarray
    """(npts,) |p_sim - p_colloc| [m] on the collocation grid."""
    heading_deviation: np.ndarray
    """(npts,) |psi_sim - psi_colloc| [rad] on the collocation grid."""
    wall_time_s: float
    simulation: Any = None
    """The :class:`gaussopt.simulation.SimulationResult` of the replay, every row (None for
    a streamed replay, longer than REPLAY_KEPT_ROWS rows)."""
    interrupted: bool = False
    """Whether the replay was stopped by ``should_stop`` (a signal)."""
    target_deviation: np.ndarray | None = None
    """(npts,) |p_sim - p_ref| [m]: the replay's distance from the target on the
    collocation grid (None if the replay did not reach the end)."""


@dataclass
class OptimizeResult:
    """The outcome of :meth:`Optimizer.solve`.

    ``grid`` holds the collocation trajectory: ``t`` (n,) and the reduced state, wheel
    angles, voltages and the target at every point (see :meth:`columns`); ``knots`` the
    voltage knots ``t, U1, U2``. ``success`` is IPOPT's (Solve_Succeeded or
    Solved_To_Acceptable_Level).
    """

    name: str
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    setup_time_s: float
    objective: float
    objective_terms: dict[str, float]
    grid: dict[str, np.ndarray]
    knots: dict[str, np.ndarray]
    hold: str
    duration: float
    settings: OptimizeSettings
    scheme: str
    degree: int
    intervals: int
    w: np.ndarray
    """The scaled decision vector (the best iterate)."""
    max_violation: float
    """Largest constraint violation at the returned point (scaled units)."""
    most_violated: dict[str, Any]
    hint: str = ""
    replay: Replay | None = None
    lateral: np.ndarray | None = None
    """F_lat [N] at the collocated points (when constrained)."""
    lateral_t: np.ndarray | None = None
    lateral_limit: float | None = None
    ipopt_options: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    stages: list[dict[str, Any]] = field(default_factory=list)
    """The IPOPT solves of the friction-smoothing continuation, in order: width, start,
    status and iterations of each (``iterations`` is their sum)."""
    source: str = ""
    """The problem file it solved."""
    target: dict[str, Any] | None = None
    """The target section, described (:meth:`gaussopt.problem.specs.TargetSpec.describe`)."""
    target_path: np.ndarray | None = None
    """(n, 2) [m]: the target path P(s) sampled at evenly spaced s, for the figures."""
    planned_for: str | None = None
    """Set when the problem has disturbances (a ``gaussopt track`` problem): what the
    optimisation leaves out, e.g. "the nominal robot (without disturbances)"; written to
    ``summary.json`` only then."""
    reactions: dict[str, np.ndarray] | None = None
    """The reactions at the rows of :attr:`grid` (``reactions.csv``; see
    :meth:`gaussopt.optimal.optimizer.Optimizer.grid_reactions`), each (n,)."""
    problem: dict[str, Any] = field(default_factory=dict)
    """The problem file's mapping as it was read (``Problem.raw``), for the report."""
    ipopt_status: str = ""
    """IPOPT's return status of the last solve (``status`` unless interrupted)."""
    interrupted: bool = False
    """True when the run was stopped (Ctrl-C, SIGTERM) before it finished: the arrays are
    the last iterate, ``status`` is ``interrupted`` and ``success`` is False."""

    def mark_interrupted(self) -> None:
        """Record that the run was stopped before it finished (see :attr:`interrupted`)."""
        if not self.ipopt_status:
            self.ipopt_status = self.status
        self.interrupted = True
        self.status = "interrupted"
        self.success = False
        self.hint = ""

    def __repr__(self) -> str:
        return (f"OptimizeResult(name={self.name!r}, success={self.success}, status={self.status!r}, "
                f"iterations={self.iterations}, objective={self.objective:.6g}, intervals={self.intervals}, "
                f"scheme={self.scheme!r})")

    def columns(self) -> dict[str, np.ndarray]:
        """The trajectory columns of ``trajectory.csv`` on the collocation grid."""
        keys = ("t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2", "U1", "U2",
                "phi1dot", "phi2dot", "x_ref", "y_ref")
        return {k: self.grid[k] for k in keys}

    def schedule(self) -> VoltageSchedule:
        """The optimal voltages as a schedule of their knots [s, V], held as the optimiser held
        them (``hold``): what ``simulate`` replays and ``--warm-start`` reads."""
        k = self.knots
        return VoltageSchedule(tuple(k["t"]), tuple(k["U1"]), tuple(k["U2"]), hold=self.hold)

    def tracking_errors(self) -> tuple[float, float]:
        """(max, rms) position error from the target [m] on the collocation grid; the rms is
        the time average by the scheme's quadrature, sqrt(int |e|^2 dt / T)."""
        e = np.hypot(self.grid["x"] - self.grid["x_ref"], self.grid["y"] - self.grid["y_ref"])
        q = self.grid["quad_weight"]
        return float(e.max()), float(math.sqrt(np.sum(q * e**2) / max(np.sum(q), 1e-300)))

    def target_miss(self) -> tuple[float, bool, str]:
        """(the largest distance from the target [m], whether it is within
        ``optimize.target_tolerance``, what was measured): the replay's distance on the
        collocation grid when the replay reached the end, else the collocation
        trajectory's."""
        rp = self.replay
        if rp is not None and rp.success and rp.target_deviation is not None and rp.target_deviation.size:
            miss, what = float(rp.target_deviation.max()), "the replay"
        else:
            miss, what = self.tracking_errors()[0], "the collocation trajectory"
        return miss, bool(miss <= self.settings.target_tolerance), what

    def warnings(self) -> list[str]:
        """What makes the answer miss its target (empty if nothing does)."""
        if self.interrupted:
            return []
        miss, reached, what = self.target_miss()
        if reached:
            return []
        return [f"the target is not reached: {what} ends up to {miss:.4g} m from it, more than "
                f"optimize.target_tolerance = {self.settings.target_tolerance:g} m (the target may be "
                "beyond what the robot can do within its voltage and current bounds: slow it down or "
                "shorten it)"]

    def summary(self) -> dict[str, Any]:
        """The content of ``summary.json``: ``success`` is IPOPT's success with the target
        reached (``target_reached``, ``max_target_miss_m`` within ``target_tolerance_m``);
        ``warnings`` says what is wrong with an answer that converged."""
        emax, erms = self.tracking_errors()
        miss, reached, _ = self.target_miss()
        g = self.grid
        rp = self.replay
        out = {
            "name": self.name,
            "kind": "optimize",
            "status": self.status,
            "success": self.success and reached,
            "complete": not self.interrupted,
            "target_reached": reached,
            "max_target_miss_m": miss,
            "target_tolerance_m": self.settings.target_tolerance,
            "warnings": self.warnings(),
            "ipopt_status": self.ipopt_status or self.status,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time_s,
            "setup_time_s": self.setup_time_s,
            "objective": self.objective,
            "objective_terms": self.objective_terms,
            "max_tracking_error_m": emax,
            "rms_tracking_error_m": erms,
            "replay_max_deviation_m": rp.max_position_deviation_m if rp else None,
            "replay_max_heading_deviation_rad": rp.max_heading_deviation_rad if rp else None,
            "replay_success": rp.success if rp else None,
            "replay_message": rp.message if rp else None,
            "voltage_hold": self.hold,
            "scheme": self.scheme,
            "degree": self.degree,
            "intervals": self.intervals,
            "duration_s": self.duration,
            "voltage_knots": int(self.knots["t"].size),
            "max_abs_voltage_V": float(max(np.abs(self.knots["U1"]).max(), np.abs(self.knots["U2"]).max())),
            "max_abs_current_A": float(max(np.abs(g["i1"]).max(), np.abs(g["i2"]).max())),
            "voltage_bound_V": self.settings.voltage_bound,
            "current_bound_A": self.settings.current_bound,
            "electrical_energy_J": float(np.sum(g["quad_weight"] * (g["U1"] * g["i1"] + g["U2"] * g["i2"]))),
            "max_constraint_violation": self.max_violation,
            "most_violated_constraint": self.most_violated,
            "hint": self.hint,
            "final_state": {k: float(g[k][-1]) for k in ("t", "x", "y", "psi", "V", "Omega", "i1", "i2")},
            "friction_smoothing_rad_s": self.settings.friction_smoothing,
            "stages": self.stages,
            "ipopt_options": self.ipopt_options,
            "timings_s": self.timings,
        }
        if self.lateral is not None:
            out["max_abs_lateral_force_N"] = float(np.abs(self.lateral).max())
            out["lateral_force_limit_N"] = self.lateral_limit
        if self.planned_for is not None:
            out["planned_for"] = self.planned_for
        return out

    def plot(self, outdir, target_xy: np.ndarray | None = None, figures: Any = None) -> list:
        """Write the figures (path against target, voltages, currents, lateral force if
        constrained) into ``outdir``: by ``figures`` (a
        :class:`gaussopt.output.figure_process.FigureProcess`) if given and it answers, else
        here."""
        if target_xy is None:
            target_xy = self.target_path
        replay = None
        if self.replay is not None and self.replay.success:  # the path figure draws x, y
            replay = {k: self.replay.columns[k] for k in ("x", "y")}
        lateral = None
        if self.lateral is not None:
            lateral = {"t": self.lateral_t, "F_lat": self.lateral, "limit": self.lateral_limit}
        inputs = dict(columns=self.columns(), knots=self.knots, outdir=outdir, hold=self.hold, target_xy=target_xy,
                      replay=replay, voltage_bound=self.settings.voltage_bound,
                      current_bound=self.settings.current_bound, lateral=lateral)
        if figures is not None:
            drawn = figures.draw("optimization", **inputs)
            if drawn is not None:
                return drawn
        from ..output.figures.optimization import plot_optimization  # matplotlib only when plotting

        return plot_optimization(**inputs)

    def save(self, outdir: str | Path, plots: bool = True, figures: Any = None) -> list[Path]:
        """Write ``voltages.csv``, ``trajectory.csv``, ``reactions.csv`` (the reactions on
        the collocation grid, when computed), ``summary.json`` and (with ``plots``) the
        figures into ``outdir``, ``summary.json`` last. Returns the paths written.
        ``figures``: the process that draws the figures (see :meth:`plot`)."""
        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        paths = [
            write_csv(out / "voltages.csv", self.knots),
            write_csv(out / "trajectory.csv", {**self.columns(), **({"s": self.grid["s"]} if "s" in self.grid else {})}),
        ]
        if self.reactions is not None:
            paths.append(write_csv(out / "reactions.csv", self.reactions))
        info = self.summary()
        info = {"name": self.name, "source": self.source, **info, "target": self.target, "problem": self.problem}
        if plots:
            t0 = time.perf_counter()
            paths += self.plot(out, figures=figures)
            info["timings_s"]["plots"] = time.perf_counter() - t0
        paths.append(write_json(out / "summary.json", info))
        return paths
