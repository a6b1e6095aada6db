"""Files and figures of an ensemble's load spectra: the pooled ``spectra.csv`` and
``range_mean.csv``, the pooled cumulative exceedance (:data:`gaussopt.output.figures.spectra.EXCEEDANCE_FIGURE`)
and the distribution of the runs' damage-equivalent loads (:data:`DEL_FIGURE`: a histogram
per reaction, for its lowest Wöhler exponent, with the mean, p5 and p95 marked).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from matplotlib.figure import Figure

from .common import DPI, FIGSIZE, save_figure
from .spectra import EXCEEDANCE_FIGURE, exceedance_figure, write_text_table

DEL_FIGURE = "spectra_del.png"
"""The distribution of the runs' DELs."""


def _panels(n: int) -> tuple[Figure, np.ndarray]:
    ncols = 1 if n == 1 else 2
    nrows = (n + ncols - 1) // ncols
    fig = Figure(figsize=(FIGSIZE[0], max(FIGSIZE[1], 1.9 * nrows)), dpi=DPI, layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes


def del_figure(distribution: Mapping[str, Mapping[str, Mapping[str, float]]],
               dels: Mapping[str, Mapping[str, Sequence[float]]], units: Mapping[str, str] | None = None):
    """Histograms of the runs' DELs, one panel per reaction at its first exponent key,
    with the mean (solid), p5 and p95 (dashed)."""
    reactions = list(dels)
    fig, axes = _panels(max(len(reactions), 1))
    for ax, r in zip(axes, reactions):
        m = next(iter(dels[r]))
        v = np.asarray(dels[r][m], dtype=float)
        v = v[np.isfinite(v)]
        d = distribution[r][m]
        if v.size:
            ax.hist(v, bins=min(30, max(5, v.size // 5)), color="C0", alpha=0.7)
            ax.axvline(d["mean"], color="k", lw=1.2, label="mean")
            for p in ("p5", "p95"):
                ax.axvline(d[p], color="k", ls="--", lw=0.8)
        unit = (units or {}).get(r, "")
        ax.set_title(f"{r}: DEL, M = {m}", fontsize=9)
        ax.set_xlabel(f"DEL [{unit}]" if unit else "DEL", fontsize=8)
        ax.set_ylabel("runs", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"damage-equivalent loads over {max((len(x) for y in dels.values() for x in y.values()), default=0)}"
                 " runs (mean solid, p5 and p95 dashed)", fontsize=10)
    return fig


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
        paths.append(save_figure(exceedance_figure(exceedance, units), out / EXCEEDANCE_FIGURE, dpi=DPI))
        paths.append(save_figure(del_figure(distribution, dels, units), out / DEL_FIGURE, dpi=DPI))
    return paths
