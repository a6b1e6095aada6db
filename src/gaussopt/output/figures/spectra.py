"""Figures and files of the load spectra of a run's reactions: cumulative exceedance
(cycles against range, log scale), the reactions' PSDs, and the realised road's PSD against
its ISO 8608 class band; the tables with a ``reaction`` text column (``spectra.csv``,
``range_mean.csv``, ``psd.csv``) and ``spectra.json``, each written atomically.

The figures take the tables the spectra are written as (columns of ``spectra.csv`` with
its cumulative exceedance, ``psd.csv``, ``road_psd.csv``), so they are drawn the same
from a run in memory or from a folder. Built on :class:`matplotlib.figure.Figure`
directly, never through ``pyplot``, at the size and resolution of the run's figures
(:data:`gaussopt.output.figures.common.FIGSIZE`, :data:`gaussopt.output.figures.common.DPI`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import LogLocator, NullFormatter

from ..json_file import write_json
from ..tables import text_table, write_csv, write_text_table  # noqa: F401  (text_table: named here too)
from .common import DPI, FIGSIZE, save_figure

__all__ = ["EXCEEDANCE_FIGURE", "PSD_FIGURE", "ROAD_PSD_FIGURE", "TITLE_Y", "exceedance_figure", "psd_figure",
           "panel_grid", "road_psd_figure", "text_table", "write_spectra", "write_spectra_figures", "write_text_table"]

EXCEEDANCE_FIGURE = "spectra_exceedance.png"
PSD_FIGURE = "spectra_psd.png"
ROAD_PSD_FIGURE = "road_psd.png"


GRID_MARGINS = {"left": 0.11, "right": 0.98, "bottom": 0.07, "top": 0.92, "hspace": 0.75, "wspace": 0.32}
"""Fixed margins of the per-reaction grids (constrained layout measures every tick label of
the log axes on a first draw, most of a figure's time)."""
TITLE_Y = 1.0
"""Where the panels' titles sit, in axes units: given, matplotlib does not measure every
tick label of a panel to place its title (a quarter of a figure's time), and the panels
have no ticks on top, so it is where it would place them."""


def _rows_of(columns: Mapping[str, Any], reaction: str) -> np.ndarray:
    return np.array([r == reaction for r in columns["reaction"]], dtype=bool)


def _reactions(columns: Mapping[str, Any]) -> list[str]:
    seen: list[str] = []
    for r in columns["reaction"]:
        if r not in seen:
            seen.append(r)
    return seen


def panel_grid(n: int) -> tuple[Figure, np.ndarray]:
    """A grid of ``n`` panels (two columns) with the fixed :data:`GRID_MARGINS`."""
    ncols = 1 if n == 1 else 2
    nrows = (n + ncols - 1) // ncols
    fig = Figure(figsize=(FIGSIZE[0], max(FIGSIZE[1], 1.9 * nrows)), dpi=DPI)
    fig.subplots_adjust(**GRID_MARGINS)
    grid = fig.add_gridspec(nrows, ncols)  # only the panels drawn (an empty cell makes no axes)
    axes = np.array([fig.add_subplot(grid[k // ncols, k % ncols]) for k in range(n)], dtype=object)
    return fig, axes


def exceedance_figure(columns: Mapping[str, Any], units: Mapping[str, str] | None = None) -> Figure:
    """Cumulative exceedance per reaction: the cycles of range at least S against S, the
    cycles on a log scale (a step per range bin).

    Parameters
    ----------
    columns : Mapping
        ``reaction`` (names), ``range_low`` [unit] and ``exceedance`` (cycles), one row
        per range bin.
    units : Mapping[str, str], optional
        The unit of each reaction (default N).
    """
    units = dict(units or {})
    names = _reactions(columns)
    fig, axes = panel_grid(max(len(names), 1))
    lows, exc = np.asarray(columns["range_low"], dtype=float), np.asarray(columns["exceedance"], dtype=float)
    for ax, name in zip(axes, names):
        rows = _rows_of(columns, name)
        s, n = lows[rows], exc[rows]
        keep = n > 0.0
        if np.any(keep):
            ax.step(n[keep], s[keep], where="post", color="C0", lw=1.3)
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(LogLocator(base=10.0))
        ax.xaxis.set_minor_locator(LogLocator(base=10.0, subs=(2.0, 5.0)))  # (each tick is an artist)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("cycles exceeding", fontsize=8)
        ax.set_ylabel(f"range [{units.get(name, 'N')}]", fontsize=8)
        ax.set_title(name, fontsize=9, y=TITLE_Y)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Rainflow range exceedance (ASTM E1049-85)", fontsize=10)
    return fig


def psd_figure(columns: Mapping[str, Any], units: Mapping[str, str] | None = None) -> Figure:
    """The PSD of each reaction (Welch), log-log, without the zero frequency.

    Parameters
    ----------
    columns : Mapping
        ``reaction``, ``frequency`` [Hz] and ``psd`` [unit^2/Hz], as ``psd.csv``.
    """
    units = dict(units or {})
    names = _reactions(columns)
    fig, axes = panel_grid(max(len(names), 1))
    f, p = np.asarray(columns["frequency"], dtype=float), np.asarray(columns["psd"], dtype=float)
    for ax, name in zip(axes, names):
        rows = _rows_of(columns, name) & (f > 0.0) & (p > 0.0)
        if np.any(rows):
            ax.loglog(f[rows], p[rows], color="C1", lw=1.0)
        unit = units.get(name, "N")
        ax.set_xlabel("f [Hz]", fontsize=8)
        ax.set_ylabel(f"PSD [{unit}^2/Hz]", fontsize=8)
        ax.set_title(name, fontsize=9, y=TITLE_Y)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Power spectral density of the reactions (Welch)", fontsize=10)
    return fig


def road_psd_figure(columns: Mapping[str, Any], road_class: str | None = None) -> Figure:
    """The realised road's displacement PSD in spatial frequency, and for an ISO 8608
    road its class's band (Gd(n0) / 2 ... 2 Gd(n0), waviness 2) and geometric mean.

    Parameters
    ----------
    columns : Mapping
        ``spatial_frequency`` [cycles/m], ``psd`` [m^3]; with a class also
        ``class_low``, ``class_mean``, ``class_high`` [m^3], as ``road_psd.csv``.
    road_class : str, optional
        The ISO 8608 class (A ... H), for the legend.
    """
    n, p = np.asarray(columns["spatial_frequency"], dtype=float), np.asarray(columns["psd"], dtype=float)
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.11, top=0.93)
    ax = fig.subplots()
    rows = (n > 0.0) & (p > 0.0)
    ax.loglog(n[rows], p[rows], color="0.25", lw=1.2, label="realised road")
    if road_class is not None and "class_low" in columns:
        lo, mid, hi = (np.asarray(columns[k], dtype=float)[rows] for k in ("class_low", "class_mean", "class_high"))
        ax.fill_between(n[rows], lo, hi, color="C0", alpha=0.2, label=f"ISO 8608 class {road_class}")
        ax.loglog(n[rows], mid, color="C0", ls="--", lw=1.0, label=f"class {road_class}: Gd(n0) (n/n0)^-2")
    ax.set_xlabel("spatial frequency n [cycles/m]")
    ax.set_ylabel("Gd(n) [m^3]")
    ax.set_title("Road displacement PSD")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    return fig


def write_spectra_figures(
    outdir: str | os.PathLike[str],
    exceedance: Mapping[str, Any],
    psd: Mapping[str, Any],
    units: Mapping[str, str] | None = None,
    road: Mapping[str, Any] | None = None,
    road_class: str | None = None,
) -> Sequence[Path]:
    """Write :data:`EXCEEDANCE_FIGURE`, :data:`PSD_FIGURE` and, with ``road``,
    :data:`ROAD_PSD_FIGURE` into ``outdir``; the paths written."""
    out = Path(outdir)
    paths = [save_figure(exceedance_figure(exceedance, units), out / EXCEEDANCE_FIGURE, dpi=DPI),
             save_figure(psd_figure(psd, units), out / PSD_FIGURE, dpi=DPI)]
    if road is not None:
        paths.append(save_figure(road_psd_figure(road, road_class), out / ROAD_PSD_FIGURE, dpi=DPI))
    return paths


def write_spectra(
    outdir: str | os.PathLike[str],
    tables: Mapping[str, Mapping[str, Any]],
    document: Mapping[str, Any] | None,
    exceedance: Mapping[str, Any],
    units: Mapping[str, str] | None = None,
    road: Mapping[str, Any] | None = None,
    road_class: str | None = None,
    figures: bool = True,
) -> list[Path]:
    """Write the spectra's files into ``outdir``: each of ``tables`` (file name -> columns,
    e.g. ``spectra.csv``), ``road_psd.csv`` with ``road``, ``spectra.json`` (``document``,
    unless None: a run puts its spectra block into its own summary) and, with ``figures``,
    :func:`write_spectra_figures`; the paths written."""
    out = Path(outdir)
    paths = [write_text_table(out / name, cols) for name, cols in tables.items()]
    if road is not None:
        paths.append(write_csv(out / "road_psd.csv", road))
    if document is not None:
        paths.append(write_json(out / "spectra.json", document))
    if figures:
        paths += write_spectra_figures(out, exceedance, tables["psd.csv"], units, road, road_class)
    return list(paths)
