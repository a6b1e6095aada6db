"""Files and figures of an ensemble's load spectra: the pooled ``spectra.csv`` and
``range_mean.csv``, the pooled cumulative exceedance (:data:`gaussopt.output.figures.spectra.EXCEEDANCE_FIGURE`)
and the distribution of the runs' damage-equivalent loads (:data:`DEL_FIGURE`: a histogram
per reaction, for its lowest Wöhler exponent, with the mean, p5 and p95 marked).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .common import DPI, FIGSIZE, save_figure
from .spectra import EXCEEDANCE_FIGURE, TITLE_Y, exceedance_figure, panel_grid, write_text_table

DEL_FIGURE = "spectra_del.png"
"""The distribution of the runs' DELs."""


def del_figure(distribution: Mapping[str, Mapping[str, Mapping[str, float]]],
               dels: Mapping[str, Mapping[str, Sequence[float]]], units: Mapping[str, str] | None = None):
    """Histograms of the runs' DELs, one panel per reaction at its first exponent key,
    with the mean (solid), p5 and p95 (dashed)."""
    reactions = list(dels)
    fig, axes = panel_grid(max(len(reactions), 1))
    for ax, r in zip(axes, reactions):
        m = next(iter(dels[r]))
        v = np.asarray(dels[r][m], dtype=float)
        v = v[np.isfinite(v)]
        d = distribution[r][m]
        if v.size:
            counts, edges = np.histogram(v, bins=min(30, max(5, v.size // 5)))
            ax.stairs(counts, edges, fill=True, color="C0", alpha=0.7)  # one artist, as hist's bars
            ax.axvline(d["mean"], color="k", lw=1.2, label="mean")
            for p in ("p5", "p95"):
                ax.axvline(d[p], color="k", ls="--", lw=0.8)
        unit = (units or {}).get(r, "")
        ax.set_title(f"{r}: DEL, M = {m}", fontsize=9, y=TITLE_Y)
        ax.set_xlabel(f"DEL [{unit}]" if unit else "DEL", fontsize=8)
        ax.set_ylabel("runs", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"damage-equivalent loads over {max((len(x) for y in dels.values() for x in y.values()), default=0)}"
                 " runs (mean solid, p5 and p95 dashed)", fontsize=10)
    return fig


def ensemble_spectra_jobs(
    outdir: str | os.PathLike[str],
    exceedance: Mapping[str, Any],
    units: Mapping[str, str] | None,
    distribution: Mapping[str, Any],
    dels: Mapping[str, Mapping[str, Sequence[float]]],
) -> list[tuple[Path, Callable[[], Path]]]:
    """The pooled exceedance (:data:`EXCEEDANCE_FIGURE`) and :data:`DEL_FIGURE` as jobs
    (:func:`gaussopt.output.figures.jobs.figure_jobs`): (file, a call that writes it)."""
    out = Path(outdir)
    exc, dist = out / EXCEEDANCE_FIGURE, out / DEL_FIGURE
    return [(exc, lambda: save_figure(exceedance_figure(exceedance, units), exc, dpi=DPI)),
            (dist, lambda: save_figure(del_figure(distribution, dels, units), dist, dpi=DPI))]


def write_ensemble_spectra(
    outdir: str | os.PathLike[str],
    tables: Mapping[str, Mapping[str, Any]],
    exceedance: Mapping[str, Any],
    units: Mapping[str, str] | None,
    distribution: Mapping[str, Any],
    dels: Mapping[str, Mapping[str, Sequence[float]]],
    figures: bool = True,
) -> list[Path]:
    """Write the pooled tables (file name -> columns) and, with ``figures``, the pooled
    exceedance and :data:`DEL_FIGURE` into ``outdir``; the paths written."""
    out = Path(outdir)
    paths = [write_text_table(out / name, cols) for name, cols in tables.items()]
    if figures:
        paths += [write() for _, write in ensemble_spectra_jobs(out, exceedance, units, distribution, dels)]
    return paths
