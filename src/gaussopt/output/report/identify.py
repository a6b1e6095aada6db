"""The page of an identify folder (``gaussopt identify --out``): the fit (IPOPT's
status, the residual variance, the replay of the fitted robot in the exact simulator), the
identified parameters with their standard errors, initial guesses and bounds, their
correlations, what the log could not tell (the identifiability notes), the residuals
against the noise, the fitted initial state, the figures and the peaks of the estimated
reactions.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..figures.identify import plot_identify
from ..figures.reactions import plot_gauss
from ..tables import read_csv
from .document import Heading, Page, Paragraph, Table, figure_blocks, fmt, is_png
from .folder import ReportError, one_line

FILES = ("trajectory.csv", "reactions.csv", "summary.json")
FIGURES = ("fit.png", "residuals.png", "reactions.png", "gauss_Z.png")
"""The figures the report shows (drawn here when missing; ``gauss_Z.png`` always)."""
REACTION_PEAKS = (
    ("R12", "|R12| = hypot(R12_x, R12_y), wheels on the platform at A (eq. 19)", "N"),
    ("M12", "|M12|, their moment about A", "N m"),
    ("F_lat", "|F_lat|, ground's lateral force on the axle", "N"),
    ("F_trac1", "|F_trac1|, traction on wheel 1 (right)", "N"),
    ("F_trac2", "|F_trac2|, traction on wheel 2 (left)", "N"),
)


class IdentifyFolderError(ValueError):
    """An identify folder is missing a file or holds a malformed one (one line naming it)."""


@dataclass(frozen=True)
class IdentifyFolder:
    """The content of an identify folder, read and checked."""

    path: Path
    trajectory: dict[str, np.ndarray] = field(repr=False)
    """``trajectory.csv``: the fitted columns and ``<c>_measured`` (nt,) each."""
    reactions: dict[str, np.ndarray] = field(repr=False)
    summary: dict[str, Any] = field(repr=False)

    @property
    def measured(self) -> list[str]:
        """The measured columns (those with a residual in ``summary.json``)."""
        return list(self.summary.get("residual_rms", {}))


def load_identify(folder: str | os.PathLike[str]) -> IdentifyFolder:
    """Read an identify folder.

    Raises
    ------
    IdentifyFolderError
        A missing or unreadable file, a missing column or key, tables of different length.
    """
    path = Path(folder)
    missing = [n for n in FILES if not (path / n).is_file()]
    if missing:
        raise IdentifyFolderError(f"{path}: not a complete identify folder: missing {', '.join(missing)} "
                                  f"(write one with `gaussopt identify PROBLEM --out {path}`)")
    try:
        summary = json.loads((path / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise IdentifyFolderError(f"{path / 'summary.json'}: unreadable: {one_line(exc)}") from None
    for key in ("parameters", "residual_rms", "status", "noise"):
        if not isinstance(summary, dict) or key not in summary:
            raise IdentifyFolderError(f"{path / 'summary.json'}: incomplete: missing key {key!r}")
    tables = {}
    for name in ("trajectory.csv", "reactions.csv"):
        try:
            tables[name] = read_csv(path / name)
        except (OSError, ValueError, KeyError) as exc:
            raise IdentifyFolderError(f"{path / name}: unreadable: {one_line(exc)}") from None
    traj, reac = tables["trajectory.csv"], tables["reactions.csv"]
    needs = ["t", "x", "y", "psi", "V", "Omega", "i1", "i2", "U1", "U2", "stuck1", "stuck2"]
    needs += [c for m in summary["residual_rms"] for c in (m, f"{m}_measured")]
    lack = [k for k in needs if k not in traj]
    if lack:
        raise IdentifyFolderError(f"{path / 'trajectory.csv'}: incomplete: missing columns {', '.join(lack)}")
    lack = [k for k in ("t", "Z", "Z_eq18", "F_lat", "F_trac1", "F_trac2", "R12_x", "R12_y", "M12",
                        "M_fr1", "M_fr2") if k not in reac]
    if lack:
        raise IdentifyFolderError(f"{path / 'reactions.csv'}: incomplete: missing columns {', '.join(lack)}")
    if len(traj["t"]) != len(reac["t"]) or len(traj["t"]) < 2:
        raise IdentifyFolderError(f"{path / 'reactions.csv'}: incomplete: {len(reac['t'])} rows, "
                                  f"trajectory.csv has {len(traj['t'])} (at least 2 needed)")
    return IdentifyFolder(path=path, trajectory=traj, reactions=reac, summary=summary)


def draw_figures(run: IdentifyFolder) -> list[Path]:
    """Draw the figures of :data:`FIGURES` that the folder lacks, and ``gauss_Z.png``."""
    folder, drawn = run.path, []
    if not all(is_png(folder / n) for n in ("fit.png", "residuals.png", "reactions.png")):
        drawn += plot_identify(run.trajectory, run.reactions, run.measured, run.summary["noise"], folder)
    drawn.append(plot_gauss(run.reactions, folder / "gauss_Z.png"))
    return drawn


def _num(value: Any) -> float:
    """``value`` as a float if it is a number (not a bool), else NaN."""
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def _fit_section(run: IdentifyFolder) -> list:
    """The title, the sources and the table of the fit (IPOPT's status, the residual
    variance, the replay in the exact simulator, the solve time)."""
    s = run.summary
    name = s.get("name", run.path.name)
    rp = [("status (IPOPT)", s.get("status"), ""), ("success", s.get("success"), ""),
          ("complete", s.get("complete"), ""), ("iterations", s.get("iterations"), ""),
          ("log rows", s.get("rows"), ""), ("collocation intervals", s.get("intervals"), ""),
          ("duration", s.get("duration"), "s"), ("voltage hold", s.get("voltage_hold"), ""),
          ("scheme", f"{s.get('scheme')} {s.get('degree')}", ""),
          ("initial state", s.get("initial_state_mode"), ""),
          ("residual variance s^2 (1 if the noise stds are right)", s.get("residual_variance"), "-"),
          ("degrees of freedom", s.get("degrees_of_freedom"), ""),
          ("friction sign smoothing eps", s.get("friction_smoothing_rad_s"), "rad/s"),
          ("max collocation defect", s.get("max_constraint_violation"), "(scaled)"),
          ("replay in the exact simulator: max position deviation", s.get("replay_max_deviation_m"), "m"),
          ("replay: max heading deviation", s.get("replay_max_heading_deviation_rad"), "rad"),
          ("solve time", (s.get("timings_s") or {}).get("solve"), "s")]
    return [
        Heading(f"gaussopt report: {name} (identification)", level=1),
        Paragraph(f"Problem file: {s.get('source', '')}. Log: {s.get('log', '')}. Folder: {run.path}."),
        Heading("Fit", anchor="fit-section"),
        Table("fit", ("item", "value", "unit"), tuple((k, fmt(v), u) for k, v, u in rp if v is not None),
              numeric=(1,)),
    ]


def _parameters_section(params: Mapping[str, Mapping[str, Any]]) -> list:
    """The identified parameters: value, standard error [its unit and %], initial guess,
    bounds."""
    rows, data = [], []
    for k, v in params.items():
        lo, hi = _num(v.get("lower")), _num(v.get("upper"))
        bounds = f"[{fmt(lo)}, {fmt(hi) if math.isfinite(hi) else 'inf'}]"
        std = _num(v.get("std"))
        rel = abs(std / _num(v.get("value"))) if _num(v.get("value")) else math.nan
        rows.append((k, str(v.get("symbol", "")), fmt(v.get("initial")), fmt(v.get("value")),
                     fmt(std) if v.get("std") is not None else "inf (undetermined)", fmt(100 * rel),
                     str(v.get("unit", "")), bounds, fmt(bool(v.get("at_bound")))))
        data.append({"key": k, "value": repr(v.get("value")), "std": repr(v.get("std"))})
    return [
        Heading("Identified parameters", anchor="parameters-section"),
        Table("parameters", ("key", "symbol", "initial guess", "value", "std", "std [%]", "unit", "bounds",
                             "at bound"), tuple(rows), numeric=(2, 3, 4, 5), row_data=tuple(data),
              note="std: the standard error from the fit's Jacobian at the optimum, scaled by the residual "
                   "variance s^2."),
    ]


def _correlation_section(s: Mapping[str, Any], params: Mapping[str, Mapping[str, Any]]) -> list:
    """The correlation matrix of the parameters [-], rows and columns by symbol."""
    keys = list(params)
    corr = s.get("correlation") or []
    sym = [str(params[k].get("symbol", k)) for k in keys]
    crow = tuple((sym[a], *(fmt(_num(c)) for c in corr[a])) for a in range(min(len(corr), len(keys))))
    return [Heading("Correlation of the parameters", anchor="correlation-section"),
            Table("correlation", ("", *sym), crow, numeric=tuple(range(1, len(sym) + 1)))]


def _identifiability_section(s: Mapping[str, Any]) -> list:
    """What the log could not tell (the identifiability notes), or that it told all."""
    notes = s.get("identifiability") or []
    out: list = [Heading("Identifiability", anchor="identifiability-section")]
    if notes:
        out += [Paragraph(str(n.get("message", ""))) for n in notes]
    else:
        out.append(Paragraph("The log determines every identified parameter: no combination is left "
                             "undetermined, no pair has |correlation| above 0.99, and none ends at a bound."))
    return out


def _residuals_section(s: Mapping[str, Any]) -> list:
    """The rms residual of each measured column against its noise std [the column's unit]."""
    rrows = []
    for c, v in s["residual_rms"].items():
        sd = _num(s["noise"].get(c))
        rrows.append((c, fmt(v), fmt(sd), fmt(_num(v) / sd if sd else math.nan),
                      str((s.get("residual_units") or {}).get(c, "")), fmt((s.get("samples") or {}).get(c))))
    return [Heading("Residuals", anchor="residuals-section"),
            Table("residuals", ("column", "rms of fitted - measured", "noise std", "rms / std", "unit", "samples"),
                  tuple(rrows), numeric=(1, 2, 3, 5))]


def _initial_section(s: Mapping[str, Any]) -> list:
    """The initial state: fitted (with its std) or given."""
    irows = tuple((n, fmt(v.get("value")), fmt(v.get("std")) if v.get("fitted") else "given",
                   "yes" if v.get("fitted") else "no") for n, v in (s.get("initial_state") or {}).items())
    return [Heading("Initial state", anchor="initial-section"),
            Table("initial", ("state", "value", "std", "fitted"), irows, numeric=(1, 2))]


FIGURE_CAPTIONS = {
    "fit.png": ("Measured and fitted", "Each measured column against the fitted model, driven by the logged voltages."),
    "residuals.png": ("Residuals", "Fitted minus measured, with the band of +-1 noise std that weights each column."),
    "reactions.png": ("Estimated reactions", "The reactions along the fitted motion, read off the step QP's "
                      "multipliers at the fitted states: traction, lateral force, R12 and M12 (eq. 19), rolling "
                      "friction moments."),
    "gauss_Z.png": ("Gauss's Z and eq. 18", "Z at the minimum against 1/2 sum R_i^2/m_i from the multipliers, "
                    "along the fit."),
}
"""The title and caption of each figure of :data:`FIGURES`."""


def _reactions_section(run: IdentifyFolder) -> list:
    """The peak and rms of each reaction of :data:`REACTION_PEAKS` along the fit [N, N m],
    with the time [s] of the peak."""
    r, t = run.reactions, run.reactions["t"]
    prow, pdata = [], []
    for key, label, unit in REACTION_PEAKS:
        v = np.hypot(r["R12_x"], r["R12_y"]) if key == "R12" else np.abs(r[key])
        k = int(np.nanargmax(np.where(np.isfinite(v), v, -np.inf)))
        rms = float(np.sqrt(np.nanmean(v**2)))
        prow.append((label, fmt(float(v[k])), fmt(rms), unit, fmt(float(t[k]))))
        pdata.append({"key": key, "value": repr(float(v[k])), "t": repr(float(t[k]))})
    return [Heading("Estimated reactions", anchor="reactions-section"),
            Table("peaks", ("quantity", "peak", "rms", "unit", "at t [s]"), tuple(prow), numeric=(1, 2, 4),
                  row_data=tuple(pdata), note="Along the fitted trajectory on the log's rows.")]


def _energy_section(s: Mapping[str, Any]) -> list:
    """The energy balance along the fit [J] and its relative residual [-], if the summary
    has one."""
    eb = s.get("energy_balance") or {}
    if not eb:
        return []
    erows = tuple((k, fmt(v), "J" if k != "relative_residual" else "-") for k, v in eb.items())
    return [Heading("Energy balance along the fit", anchor="energy-section"),
            Table("energy", ("term", "value", "unit"), erows, numeric=(1,),
                  note="The powers integrated along the collocation polynomial; the residual is the quadrature's.")]


def identify_report(run: IdentifyFolder, images: Sequence[str]) -> list:
    """The report's blocks, in order.

    Parameters
    ----------
    run : IdentifyFolder
        The folder, read and checked (:func:`load_identify`).
    images : sequence of str
        The image files present in the folder (names); only these are shown.

    Returns
    -------
    list
        The blocks (:mod:`gaussopt.output.report.document`): the fit, the parameters, their
        correlation, the identifiability notes, the residuals, the initial state, the
        figures, the estimated reactions and the energy balance.
    """
    s = run.summary
    params: Mapping[str, Mapping[str, Any]] = s["parameters"]
    return [
        *_fit_section(run),
        *_parameters_section(params),
        *_correlation_section(s, params),
        *_identifiability_section(s),
        *_residuals_section(s),
        *_initial_section(s),
        *figure_blocks([(f, *FIGURE_CAPTIONS[f]) for f in FIGURES], set(images)),
        *_reactions_section(run),
        *_energy_section(s),
    ]


def identify_page(folder: Path):
    """The report page of an identify folder (a page builder of
    :data:`gaussopt.output.report.write.REPORT_KINDS`)."""
    try:
        run = load_identify(folder)
        drawn = draw_figures(run)
    except IdentifyFolderError as exc:
        raise ReportError(str(exc)) from None
    images = [n for n in FIGURES if is_png(Path(folder) / n)]
    return Page(blocks=tuple(identify_report(run, images)), figures=tuple(drawn))
