"""The page of a track ensemble folder (``gaussopt track --runs N``): the settings and
counts, the distributions of the closed and open loop's tracking errors and of the solve
times, the plan every run tracked, the error figure and the runs table (``runs.csv``).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .document import Block, Heading, Image, Page, Paragraph, Table, cut_rows, fmt, is_png
from .folder import need_files, read_json, read_text_table
from .track import plan_table

TRACK_ENSEMBLE_FIGURES = ("ensemble_errors.png",)
"""The figures ``gaussopt track --runs`` writes, shown when present."""

_SETTINGS = ("controller", "solver", "runs", "requested", "complete", "seed", "workers", "succeeded",
             "failed", "diverged", "deadline_misses", "failed_solves", "wall_time_s", "runs_per_s")
"""The keys of ``ensemble.json`` shown in the overview, in this order."""
_STATS = ("n", "mean", "std", "min", "p5", "p50", "p95", "max")
"""The statistics of a distribution shown, in this order."""


def _overview(e: Mapping[str, Any]) -> Table:
    """The ensemble's settings and counts."""
    rows = tuple((k, fmt(e[k])) for k in _SETTINGS if k in e)
    return Table("overview", ("item", "value"), rows, numeric=(1,))


def _distributions(e: Mapping[str, Any]) -> Table:
    """One row per distribution of ``ensemble.json`` (quantities in m shown in mm, in s in ms),
    and the open loop rms over the closed loop rms (``improvement_rms``)."""
    dists = e.get("distributions") if isinstance(e.get("distributions"), Mapping) else {}
    items = list(dists.items())
    if isinstance(e.get("improvement_rms"), Mapping):
        items.append(("improvement_rms", e["improvement_rms"]))
    rows, data = [], []
    for name, d in items:
        if not isinstance(d, Mapping):
            continue
        scale, unit = (1e3, "mm") if name.endswith("_m") else (1e3, "ms") if name.endswith("_s") else (1.0, "")
        cells = tuple(fmt(d[k] * scale if isinstance(d.get(k), float) and k != "n" else d.get(k)) for k in _STATS)
        rows.append((name, unit, *cells))
        data.append({"key": name, **{k: repr(d.get(k)) for k in _STATS if isinstance(d.get(k), (int, float))}})
    return Table("distributions", ("quantity", "unit", *_STATS), tuple(rows),
                 numeric=tuple(range(2, 2 + len(_STATS))), row_data=tuple(data),
                 note="Over the runs that succeeded; improvement_rms = open loop rms / closed loop rms.")


def _runs(folder: Path) -> Table:
    """``runs.csv`` as it is (the first rows when long)."""
    header, rows = read_text_table(folder / "runs.csv")
    kept, note = cut_rows([tuple(r) for r in rows], "runs")
    return Table("runs", tuple(header), kept, numeric=tuple(range(len(header))), note=note)


def track_ensemble_page(folder: Path) -> Page:
    """The report page of a track ensemble folder (a page builder of
    :data:`gaussopt.output.report.write.REPORT_KINDS`).

    Raises
    ------
    ReportError
        If ``ensemble.json`` or ``runs.csv`` is missing or unreadable.
    """
    folder = Path(folder)
    need_files(folder, ("ensemble.json", "runs.csv"), "track ensemble")
    e = read_json(folder / "ensemble.json")
    blocks: list[Block] = [
        Heading(f"{e.get('name', folder.name)}: closed-loop tracking ensemble", level=1),
        Paragraph(f"{fmt(e.get('runs'))} runs of the {e.get('controller', '?')} controller under random "
                  f"disturbances (seed {fmt(e.get('seed'))}), each beside the plan's voltages run open "
                  f"loop under the same realisation. Complete: {fmt(e.get('complete'))}."),
        Heading("Settings and outcome", level=3),
        _overview(e),
        Heading("Distributions", level=3),
        _distributions(e),
        Heading("Plan", level=3),
        plan_table(e),
    ]
    for name in TRACK_ENSEMBLE_FIGURES:
        if is_png(folder / name):
            blocks += [Heading("Tracking errors", level=3),
                       Image(name, "Tracking errors", "The runs' tracking errors, closed and open loop.")]
    blocks += [Heading("Runs", level=3), _runs(folder)]
    return Page(tuple(blocks))
