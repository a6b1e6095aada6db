"""The outcome of an identification: the fitted parameters with their standard errors and
correlations, what the log could not tell, the fitted trajectory and the reactions on the
log's rows; it saves itself to a folder (``gaussopt identify --out``)."""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..output.atomic import atomic_write
from ..output.json_file import write_json
from ..output.tables import write_csv
from ..problem.robot import Robot
from ..problem.schema import MAX_FILE_BYTES
from ..problem.specs import LOG_UNITS, IdentifySpec
from ..simulation.reactions import energy_balance

TRAJECTORY_COLUMNS = (
    "t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2", "U1", "U2",
    "phi1dot", "phi2dot", "stuck1", "stuck2",
)
"""The fitted columns of ``trajectory.csv`` (those of ``simulate``); then, for each
measured column c, ``c_measured`` (NaN where the log has no sample)."""
FOLDER_KIND = "identify"
"""``summary.json``'s ``kind``: what ``gaussopt report`` reads the folder as."""
IDENTIFIED_NAME = "identified.yaml"
STD_METHOD = (
    "linearised: s^2 (J' J)^-1 with J the residuals' Jacobian at the optimum and s^2 the residual "
    "variance (Gauss-Newton). On short, noisy logs the spread of the estimates can be 20-40 % larger "
    "than these stds (the model is nonlinear in the parameters): read them as a lower bound there")
"""What the reported standard deviations are (``summary.json``'s ``std_method``)."""

PARAMETER_UNITS = {
    "robot.platform.mass": "kg", "robot.platform.yaw_inertia": "kg m^2", "robot.platform.com_offset": "m",
    "robot.platform.wheelbase": "m", "robot.wheels.half_track": "m", "robot.wheels.radius": "m",
    "robot.wheels.mass": "kg", "robot.wheels.spin_inertia": "kg m^2", "robot.wheels.yaw_inertia": "kg m^2",
    "robot.motors.gear_ratio": "-", "robot.motors.constant": "V s/rad", "robot.motors.resistance": "ohm",
    "robot.motors.inductance": "H", "robot.resistance.linear": "N s/m", "robot.resistance.angular": "N m s",
    "robot.rolling_friction": "m", "robot.gravity": "m/s^2",
}
"""Units of the identifiable keys."""


@dataclass
class IdentifyResult:
    """The outcome of :meth:`gaussopt.estimation.identifier.Identifier.solve`.

    ``parameters`` maps each identified key to ``{symbol, value, std, initial, lower,
    upper, unit, at_bound}`` (SI units; ``std`` is inf for a quantity the log does not
    determine); ``correlation`` (ntheta, ntheta) is their correlation matrix in the same
    order; ``trajectory`` holds the fitted columns on the log's rows, ``measured`` the
    log's columns that the fit used, ``reactions`` the columns of ``reactions.csv``.
    ``success`` is IPOPT's (Solve_Succeeded or Solved_To_Acceptable_Level).
    """

    name: str
    source: str
    log: str
    success: bool
    status: str
    iterations: int
    settings: IdentifySpec
    keys: tuple[str, ...]
    parameters: dict[str, dict[str, Any]]
    correlation: np.ndarray
    initial_state: dict[str, dict[str, Any]]
    residual_rms: dict[str, float]
    """Root mean square of (fitted - measured) over the used samples, per column [its unit]."""
    residual_variance: float
    """s^2 = |r|^2 / (n_obs - n_P) of the weighted residuals (1 when the noise stds are right)."""
    degrees_of_freedom: int
    identifiability: list[dict[str, Any]]
    trajectory: dict[str, np.ndarray]
    measured: dict[str, np.ndarray]
    reactions: dict[str, np.ndarray]
    robot: Robot
    """The robot with the fitted values."""
    max_constraint_violation: float
    energies_at_end: np.ndarray
    rows: int
    intervals: int
    samples: dict[str, int]
    problem_raw: dict[str, Any] = field(default_factory=dict, repr=False)
    ipopt_options: dict[str, Any] = field(default_factory=dict)
    interrupted: bool = False
    replay: dict[str, Any] | None = None
    timings: dict[str, float] = field(default_factory=dict)
    fit: dict[str, Any] = field(default_factory=dict)
    """How the fit was made, for ``summary.json``: the collocation resolution
    (``max_step_s``, ``max_step_from``), the starts, the loss and its down-weighted rows."""
    warnings: list[str] = field(default_factory=list)
    """What makes the answer untrustworthy (e.g. the starts disagree); empty if nothing."""

    # ---- content -------------------------------------------------------------------------
    @property
    def complete(self) -> bool:
        """False when the solve was stopped (a signal): the files hold the last iterate."""
        return not self.interrupted

    def columns(self) -> dict[str, np.ndarray]:
        """The columns of ``trajectory.csv``: the fit, then the measurements."""
        out = {k: self.trajectory[k] for k in TRAJECTORY_COLUMNS}
        for c, v in self.measured.items():
            out[f"{c}_measured"] = v
        return out

    def summary(self) -> dict[str, Any]:
        """The content of ``summary.json``."""
        st = self.settings
        rp = self.replay or {}
        eb = energy_balance({k: np.asarray(v)[[0, -1]] for k, v in self.reactions.items()
                             if k.startswith("E_")}) if len(self.reactions.get("t", ())) > 1 else {}
        return {
            "kind": FOLDER_KIND,
            "name": self.name,
            "source": self.source,
            "log": self.log,
            "success": self.success,
            "status": self.status,
            "complete": self.complete,
            "iterations": self.iterations,
            "parameters": self.parameters,
            "correlation": self.correlation,
            "residual_rms": self.residual_rms,
            "residual_units": {c: LOG_UNITS[c] for c in self.residual_rms},
            "residual_variance": self.residual_variance,
            "degrees_of_freedom": self.degrees_of_freedom,
            "samples": self.samples,
            "noise": dict(st.noise),
            "initial_state": self.initial_state,
            "initial_state_mode": st.initial_state,
            "identifiability": self.identifiability,
            "std_method": STD_METHOD,
            "warnings": list(self.warnings),
            **self.fit,
            "rows": self.rows,
            "intervals": self.intervals,
            "duration": float(self.trajectory["t"][-1] - self.trajectory["t"][0]),
            "voltage_hold": st.voltage_hold,
            "scheme": st.scheme,
            "degree": st.degree,
            "friction_smoothing_rad_s": st.friction_smoothing,
            "max_constraint_violation": self.max_constraint_violation,
            "replay_success": rp.get("success"),
            "replay_message": rp.get("message"),
            "replay_max_deviation_m": rp.get("max_position_deviation_m"),
            "replay_max_heading_deviation_rad": rp.get("max_heading_deviation_rad"),
            "replay_max_current_deviation_A": rp.get("max_current_deviation_A"),
            "energy_balance": eb,
            "final_state": {k: float(self.trajectory[k][-1]) for k in ("t", "x", "y", "psi", "V", "Omega", "i1", "i2")},
            "ipopt_options": self.ipopt_options,
            "timings_s": self.timings,
            "problem": self.problem_raw,
        }

    def identified_problem(self) -> tuple[dict[str, Any], list[str]]:
        """The problem with the fitted robot (and, for a fitted initial state, the fitted
        ``initial``), and the log's voltages as its ``voltages`` and ``simulation``, so that
        ``gaussopt simulate`` replays the logged experiment with the fitted robot. Returns
        the mapping and notes on what could not be carried over."""
        data = copy.deepcopy(self.problem_raw) if isinstance(self.problem_raw, dict) else {}
        notes: list[str] = []
        robot = data.setdefault("robot", {})
        for key, info in self.parameters.items():
            node = robot
            parts = key.split(".")[1:]
            for part in parts[:-1]:
                node = node.setdefault(part, {})
            node[parts[-1]] = float(info["value"])
            if parts == ["motors", "constant"] and isinstance(robot.get("motors"), dict):
                robot["motors"].pop("datasheet", None)
        if any(v["fitted"] for v in self.initial_state.values()):
            data["initial"] = {k: float(v["value"]) for k, v in self.initial_state.items()}
        t = self.trajectory["t"] - self.trajectory["t"][0]
        U = np.column_stack([self.trajectory["U1"], self.trajectory["U2"]])
        keep = np.concatenate([[True], np.any(U[1:] != U[:-1], axis=1)])
        data["voltages"] = [{"t": float(t[k]), "U1": float(U[k, 0]), "U2": float(U[k, 1])} for k in np.flatnonzero(keep)]
        data["simulation"] = {"duration": float(t[-1]), "dt": float(min(1e-3, float(np.min(np.diff(t)))))}
        if self.settings.voltage_hold == "linear":
            notes.append("the log was fitted with a linear voltage hold; a problem file holds each voltage "
                         "until the next entry, so `voltages` are the log's rows held constant")
        if isinstance(data.get("identify"), dict):
            data["identify"]["log"] = str(Path(self.log).resolve())
        return data, notes

    # ---- files ---------------------------------------------------------------------------
    def plot(self, outdir) -> list[Path]:
        """Write the figures (measured against fitted, residuals, reactions) into ``outdir``."""
        from ..output.figures.identify import plot_identify  # matplotlib only when plotting
        from ..output.rounding import rounding_levels

        return plot_identify(self.columns(), self.reactions, list(self.measured),
                             dict(self.settings.noise), outdir, rounding=rounding_levels(self.robot))

    def save(self, outdir: str | Path, plots: bool = True) -> list[Path]:
        """Write ``trajectory.csv``, ``reactions.csv``, ``identified.yaml``, ``summary.json``
        and (with ``plots``) the figures into ``outdir``; return the paths written."""
        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        paths = [write_csv(out / "trajectory.csv", self.columns()), write_csv(out / "reactions.csv", self.reactions)]
        data, notes = self.identified_problem()
        header = (f"# {self.name}: the robot identified from {Path(self.log).name} by gaussopt identify "
                  f"({self.status}).\n")
        text = header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
        if len(text.encode("utf-8")) > MAX_FILE_BYTES:
            data.pop("voltages", None)
            data.pop("simulation", None)
            notes.append(f"the log's voltages are too many for a problem file (more than {MAX_FILE_BYTES} bytes): "
                         "identified.yaml has no voltages or simulation section")
            text = header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
        paths.append(atomic_write(out / IDENTIFIED_NAME, lambda fh: fh.write(text)))
        info = self.summary()
        info["identified_notes"] = notes
        paths += self._write_spectra(out, info, plots)
        if plots:
            t0 = time.perf_counter()
            paths += self.plot(out)
            info["timings_s"]["plots"] = time.perf_counter() - t0
        paths.append(write_json(out / "summary.json", info))
        return paths

    def _write_spectra(self, out: Path, info: dict[str, Any], plots: bool) -> list[Path]:
        """With a ``spectra`` section in the problem: the load spectra of the reactions
        along the identified log (:class:`gaussopt.simulation.run_spectra.RunSpectra`;
        no PSDs where the log is not uniformly sampled), ``info["spectra"]`` and the paths
        written; a warning instead where the log ends before ``spectra.from``."""
        from ..problem import ProblemError, parse_problem

        try:
            problem = parse_problem(self.problem_raw, self.source)
        except (ProblemError, ValueError, TypeError):
            return []
        if problem.spectra is None or not len(self.reactions.get("t", ())):
            return []
        from ..fatigue import SpectraError  # scipy.signal only with a spectra section
        from ..simulation.run_spectra import RunSpectra

        t = np.asarray(self.reactions["t"], dtype=float)
        dt = np.diff(t)
        uniform = dt.size > 0 and float(np.ptp(dt)) <= 1e-9 * float(np.max(np.abs(dt)))
        spectra = RunSpectra(problem, self.reactions, psd=uniform, road_psd=False)
        spectra.add(self.trajectory, self.reactions)
        try:
            result = spectra.finish()
        except SpectraError as err:
            info.setdefault("warnings", []).append(f"no load spectra: {err}")
            return []
        info["spectra"], files = spectra.write(out, result, figures=plots and uniform)
        if not uniform:
            info["spectra"]["psd"] = "none: the log is not uniformly sampled"
        return files


