"""The page of an ensemble folder (``gaussopt simulate --runs N``): the settings and
outcome, the band and peak figures, the distributions of the peaks and of the final state,
the bands' widest spread, the failed runs and the runs table (whatever columns ``runs.csv``
has).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ...problem import describe
from ..figures.ensemble import plot_ensemble
from .document import (
    Block,
    Heading,
    Page,
    Paragraph,
    Table,
    cut_rows,
    figure_blocks,
    fmt,
    is_png,
)
from .folder import (
    ENSEMBLE_FIGURES,
    ENSEMBLE_FILES,
    ReportError,
    need_files,
    one_line,
    problem_of,
    read_folder_table,
    read_json,
    read_text_table,
)
from .tables import disturbance_blocks, parameter_table, peak_of

# ---- ensemble folders -----------------------------------------------------------------------

_DIST_STATS = ("n", "mean", "std", "sem", "min", "p5", "p25", "p50", "p75", "p95", "max")
"""The statistics of a distribution in ``ensemble.json``, in the order shown (any other
key a distribution has is shown after them)."""


_STATE_UNITS = {"t": "s", "x": "m", "y": "m", "psi": "rad", "V": "m/s", "Omega": "rad/s", "i1": "A", "i2": "A"}
"""Units of the state quantities (for distributions that do not carry theirs)."""


def _distribution_table(anchor: str, dists: Any, what: str) -> Table:
    """One row per quantity of a mapping quantity -> {unit, n, mean, ...}."""
    if not isinstance(dists, dict) or not dists:
        return Table(anchor, (what,), (), note="None recorded.")
    keys: list[str] = []
    for d in dists.values():
        if isinstance(d, dict):
            for k in d:
                if k != "unit" and k not in keys:
                    keys.append(k)
    first_seen = {k: j for j, k in enumerate(keys)}
    keys.sort(key=lambda k: (_DIST_STATS.index(k) if k in _DIST_STATS else len(_DIST_STATS), first_seen[k]))
    rows, data = [], []
    for q, d in dists.items():
        if not isinstance(d, dict):
            continue
        rows.append((str(q), str(d.get("unit", _STATE_UNITS.get(str(q), ""))), *(fmt(d.get(k)) for k in keys)))
        data.append({"key": str(q), **{k: repr(d.get(k)) for k in keys if isinstance(d.get(k), (int, float))}})
    return Table(anchor, (what, "unit", *keys), tuple(rows), numeric=tuple(range(2, 2 + len(keys))),
                 row_data=tuple(data))


def _ensemble_overview(e: Mapping[str, Any]) -> Table:
    """The ensemble's settings and counts from ``ensemble.json`` (lists and nested results left out)."""
    skip = {"name", "source", "realisation_seeds", "failed_runs", "peaks", "final", "problem",
            "run_wall_time_s", "run_cpu_time_s", "kind"}
    rows = []
    for k, v in e.items():
        if k in skip or isinstance(v, (dict, list)):
            continue
        rows.append((k, fmt(v)))
    return Table("ensemble", ("item", "value"), tuple(rows), numeric=(1,),
                 note=str(e.get("realisation_seeds", "")))


def _runs_table(header: list[str], body: list[list[str]]) -> Table:
    """The rows of ``runs.csv``, numbers formatted as the other tables' cells (cut at :data:`MAX_TABLE_ROWS`)."""
    def cell(text: str) -> str:
        for number in (int, float):
            try:
                return fmt(number(text))
            except ValueError:
                pass
        return text

    rows = [tuple(cell(c) for c in r) for r in body]
    rows_cut, note = cut_rows(rows, "runs")
    numeric = tuple(j for j, h in enumerate(header) if h != "status")
    return Table("runs", tuple(header), rows_cut, numeric=numeric,
                 note=f"runs.csv: one row per run, in index order. {note}".strip())


def _band_spread_table(bands: Mapping[str, np.ndarray]) -> Table:
    """For each band quantity of ``ensemble.csv`` (a ``<q>_p5`` and ``<q>_p95`` column):
    the widest 5-95 % spread over the runs, and when."""
    rows, data = [], []
    t = bands["t"]
    for col in bands:
        if not col.endswith("_p95"):
            continue
        q = col[: -len("_p95")]
        if f"{q}_p5" not in bands:
            continue
        spread = bands[col] - bands[f"{q}_p5"]
        pk = peak_of(q, q, "", t, spread)
        rows.append((q, fmt(pk.value), fmt(pk.t)))
        data.append({"key": q, "value": repr(pk.value), "t": repr(pk.t)})
    return Table("bands", ("quantity", "widest 5-95 % spread", "at t [s]"), tuple(rows), numeric=(1, 2),
                 row_data=tuple(data), note="ensemble.csv holds the mean and the percentiles of each "
                 "quantity against t; the units are those of trajectory.csv and reactions.csv.")


def ensemble_page(folder: str | os.PathLike[str]) -> Page:
    """The page of an ensemble folder (``gaussopt simulate --runs N --out``): needs
    ``ensemble.json``; shows ``ensemble.csv`` and ``runs.csv`` when present (an interrupted
    ensemble may lack them) and draws the band and peak figures if they are missing."""
    path = Path(folder)
    if not path.is_dir():
        raise ReportError(f"{path}: not an ensemble folder: no such directory")
    need_files(path, ENSEMBLE_FILES, "ensemble")
    epath = path / "ensemble.json"
    e = read_json(epath)
    name = str(e.get("name") or path.name)
    bands = read_folder_table(path / "ensemble.csv", ("t",), min_rows=1) if (path / "ensemble.csv").is_file() else None
    runs = read_text_table(path / "runs.csv") if (path / "runs.csv").is_file() else None

    drawn: list[Path] = []
    notes: list[str] = []
    if bands is not None and runs is not None and not all(is_png(path / f) for f in ENSEMBLE_FIGURES):
        header, body = runs
        ok = [r for r in body if "success" not in header or r[header.index("success")].strip() == "1"]
        peaks = {h[: -len("peak_of")]: np.array([float(r[j]) for r in ok])
                 for j, h in enumerate(header) if h.endswith("peak_of")}
        try:
            drawn += plot_ensemble(bands, peaks, path, title=name, runs=len(ok))
        except (KeyError, ValueError) as exc:
            notes.append(f"The ensemble figures could not be drawn from the tables ({one_line(exc)}).")
    figures = [(f, t, c) for f, t, c in (
        ("ensemble_bands.png", "Bands",
         "The 5-95 % and 25-75 % bands, the median and the mean over the runs against t."),
        ("ensemble_peaks.png", "Peak distributions", "Histograms of the runs' peak reactions."),
    )]
    figures += [(p.name, p.stem.replace("_", " "), "") for p in sorted(path.glob("ensemble_*.png"))
                if p.name not in ENSEMBLE_FIGURES]
    have = {f for f, _, _ in figures if is_png(path / f)}
    problem = problem_of(e, epath)

    blocks: list[Block] = [
        Heading(f"gaussopt report: {name} (ensemble)", level=1),
        Paragraph(f"Problem file: {e.get('source', '')}. Folder: {path}."),
    ]
    if e.get("complete") is False:
        blocks.append(Paragraph("This ensemble did not finish: the statistics below are those of the "
                                "runs that had finished when it stopped."))
    blocks += [Heading("Ensemble", anchor="ensemble-section"), _ensemble_overview(e)]
    if problem is not None:
        derived = describe(problem)
        blocks += [
            Heading("Robot parameters", anchor="parameters-section"),
            parameter_table(problem, derived),
            *disturbance_blocks(problem, e.get("seed")),
        ]
    blocks += figure_blocks(figures, have)
    blocks += [Paragraph(n) for n in notes]
    blocks += [
        Heading("Peak distributions", anchor="peaks-section"),
        _distribution_table("peaks", e.get("peaks"), "peak of |quantity|"),
        Heading("Final state", level=3),
        _distribution_table("final", e.get("final"), "final"),
        Heading("Wall and CPU time per run", level=3),
        _distribution_table("times", {k: {"unit": "s", **e[k]} for k in ("run_wall_time_s", "run_cpu_time_s")
                                      if isinstance(e.get(k), dict)}, "time"),
    ]
    if bands is not None:
        blocks += [Heading("Bands", anchor="bands-section"), _band_spread_table(bands)]
    failed = e.get("failed_runs") if isinstance(e.get("failed_runs"), list) else []
    blocks.append(Heading("Failed runs", anchor="failed-section"))
    if failed:
        rows = tuple((fmt(f.get("run")), fmt(f.get("seed")), str(f.get("status", "")), fmt(f.get("t_final")),
                      str(f.get("message", ""))) for f in failed if isinstance(f, dict))
        rows_cut, note = cut_rows(list(rows), "failed runs")
        blocks.append(Table("failed", ("run", "seed", "status", "t_final [s]", "message"), rows_cut,
                            numeric=(0, 1, 3), note=note))
    else:
        blocks.append(Paragraph("None."))
    blocks.append(Heading("Runs", anchor="runs-section"))
    if runs is not None:
        blocks.append(_runs_table(*runs))
    else:
        blocks.append(Paragraph("This folder has no runs.csv."))
    return Page(tuple(blocks), tuple(drawn))
