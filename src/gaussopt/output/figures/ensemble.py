"""The figures of an ensemble (``gaussopt simulate --runs``): percentile bands of the
motion and the reactions against time, of the loads and the suspension, and histograms of
the runs' peak reactions.

They take the columns of ``ensemble.csv`` (the bands) and the runs' peaks of ``runs.csv``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from .common import DPI, FIGSIZE, columns_of, mark_zero_to_rounding, save_figure

__all__ = [
    "ENSEMBLE_BANDS",
    "ENSEMBLE_LOAD_BANDS",
    "ENSEMBLE_PEAKS",
    "ensemble_bands_figure",
    "ensemble_jobs",
    "ensemble_loads_figure",
    "ensemble_peaks_figure",
    "plot_ensemble",
]

ENSEMBLE_BANDS = (
    ("V", "V [m/s]"),
    ("Omega", "Omega [rad/s]"),
    ("F_lat", "F_lat [N]"),
    ("R12", "|R12| [N]"),
)
"""The band panels of :func:`ensemble_bands_figure`: quantity and axis label."""
ENSEMBLE_LOAD_BANDS = (
    ("N1", "N1, wheel 1 [N]"),
    ("N2", "N2, wheel 2 [N]"),
    ("z", "z [m]"),
    ("F_susp", "F_susp [N]"),
)
"""The band panels of :func:`ensemble_loads_figure`: what the road changes (eq. 16-17)."""
ENSEMBLE_PEAKS = (
    ("F_lat", "peak |F_lat| [N]", "C2"),
    ("R12", "peak |R12| [N]", "C1"),
    ("M12", "peak |M12| [N m]", "C4"),
    ("F_susp", "peak |F_susp| [N]", "C0"),
    ("N_max", "greatest normal load [N]", "C3"),
    ("N_min", "least normal load [N]", "C5"),
)
"""The histograms of :func:`ensemble_peaks_figure`: quantity, axis label and colour."""


def _ensemble_figure(nrows: int, ncols: int, **kw) -> tuple[Figure, np.ndarray]:
    """A grid of panels with fixed margins: the ensemble's figures are drawn at the end of
    a command whose whole time counts, and a layout engine costs a third of a figure."""
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    axes = fig.subplots(nrows, ncols, **kw)
    fig.subplots_adjust(left=0.11, right=0.98, bottom=0.1, top=0.9, wspace=0.42 if ncols == 2 else 0.25,
                        hspace=0.12 if kw.get("sharex") else 0.4)
    return fig, axes.ravel()


def _bands_figure(c: Mapping[str, np.ndarray], panels, suptitle: str, rounding: Mapping[str, float]) -> Figure:
    """Four panels of percentile bands against t, one per (quantity, label) of ``panels``."""
    fig, axes = _ensemble_figure(2, 2, sharex=True)
    t = c["t"]
    for ax, (q, label) in zip(axes, panels):
        values = np.concatenate([c[f"{q}_{s}"] for s in ("mean", "p5", "p95")])
        level = rounding.get(q)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.4)
        if level is not None and np.isfinite(values).any() and np.nanmax(np.abs(values)) < level:
            mark_zero_to_rounding(ax, values, level, label)
            continue
        ax.fill_between(t, c[f"{q}_p5"], c[f"{q}_p95"], color="C0", alpha=0.2, lw=0, label="5-95 %")
        ax.fill_between(t, c[f"{q}_p25"], c[f"{q}_p75"], color="C0", alpha=0.45, lw=0, label="25-75 %")
        ax.plot(t, c[f"{q}_p50"], color="C0", lw=1.2, label="median")
        ax.plot(t, c[f"{q}_mean"], color="C3", lw=1.0, ls="--", label="mean")
    for ax in axes[2:]:
        ax.set_xlabel("t [s]")
    axes[0].legend(loc="best", fontsize="x-small")
    fig.suptitle(suptitle, fontsize="medium")
    return fig


def _band_keys(panels) -> list[str]:
    """The columns of ``ensemble.csv`` that the band panels ``panels`` draw."""
    return ["t"] + [f"{q}_{s}" for q, _ in panels for s in ("mean", "p5", "p25", "p50", "p75", "p95")]


def _ensemble_title(title: str, what: str, runs: int | None) -> str:
    """The title of an ensemble figure: ``"<title>: <what> of <runs> runs"``."""
    head = f"{title}: " if title else ""
    count = f" of {runs} runs" if runs is not None else ""
    return f"{head}{what}{count}"


def ensemble_bands_figure(band_columns: Mapping[str, Any], title: str = "", runs: int | None = None,
                          rounding: Mapping[str, float] | None = None) -> Figure:
    """Percentile bands of an ensemble against t: the 5-95 % and 25-75 % bands, the median
    and the mean of V, Omega, the lateral force F_lat (+ to the left) and |R12| (eq. 19).

    Parameters
    ----------
    band_columns : mapping
        The columns of ``ensemble.csv``: ``t`` (m,) [s] and, for each quantity q of
        :data:`ENSEMBLE_BANDS`, ``q_mean``, ``q_p5``, ``q_p25``, ``q_p50``, ``q_p75``,
        ``q_p95`` (m,).
    title : str, optional
        The problem's name, for the title.
    runs : int, optional
        The number of runs, for the title.
    rounding : Mapping[str, float], optional
        Quantity -> the level [its unit] below which it is rounding: a panel whose values
        all lie below it says that its quantity is zero instead of plotting the noise
        (F_lat on a straight run is about 1e-14 N).

    Returns
    -------
    matplotlib.figure.Figure
        Four panels of bands against t [s].
    """
    c = columns_of(band_columns, _band_keys(ENSEMBLE_BANDS), "ensemble_bands_figure")
    return _bands_figure(c, ENSEMBLE_BANDS, _ensemble_title(title, "ensemble bands", runs), rounding or {})


def ensemble_loads_figure(band_columns: Mapping[str, Any], title: str = "", runs: int | None = None,
                          rounding: Mapping[str, float] | None = None) -> Figure:
    """Percentile bands, as in :func:`ensemble_bands_figure`, of what the road changes: the
    normal loads N1, N2 [N] (eq. 16), the body's vertical displacement z [m] and the
    suspension force F_susp [N], + up (eq. 17).

    Parameters
    ----------
    band_columns : mapping
        The columns of ``ensemble.csv``: ``t`` (m,) [s] and, for each quantity q of
        :data:`ENSEMBLE_LOAD_BANDS`, ``q_mean``, ``q_p5``, ``q_p25``, ``q_p50``,
        ``q_p75``, ``q_p95`` (m,).
    title, runs, rounding
        As for :func:`ensemble_bands_figure`.

    Returns
    -------
    matplotlib.figure.Figure
        Four panels of bands against t [s].
    """
    c = columns_of(band_columns, _band_keys(ENSEMBLE_LOAD_BANDS), "ensemble_loads_figure")
    return _bands_figure(c, ENSEMBLE_LOAD_BANDS, _ensemble_title(title, "loads and suspension", runs),
                         rounding or {})


def ensemble_peaks_figure(peaks: Mapping[str, Any], title: str = "", least: Mapping[str, Any] | None = None,
                          rounding: Mapping[str, float] | None = None, window: str = "") -> Figure:
    """Histograms of the runs' peak values: max |F_lat|, |R12| [N], |M12| [N m] (eq. 19),
    |F_susp| [N] (eq. 17), and the greatest and least normal load of either driving wheel
    [N]. The y axes count runs (whole numbers).

    Parameters
    ----------
    peaks : mapping
        Quantity (``F_lat``, ``R12``, ``M12``, ``F_susp``, ``N1``, ``N2``) -> (runs,) peak
        values; non-finite values are left out.
    title : str, optional
        The problem's name, for the title.
    least : mapping, optional
        ``N1``, ``N2`` -> (runs,) least values [N].
    rounding : Mapping[str, float], optional
        As for :func:`ensemble_bands_figure`: a quantity whose peaks all lie below it is
        said to be zero.
    window : str, optional
        What the peaks are taken over, for the title.

    Returns
    -------
    matplotlib.figure.Figure
        Six histograms, 2 x 3.
    """
    least = least or {}
    rounding = rounding or {}

    def values(q: str) -> np.ndarray:
        if q == "N_max":
            return np.fmax(*(np.asarray(peaks.get(k, []), dtype=float) for k in ("N1", "N2")))
        if q == "N_min":
            return np.fmin(*(np.asarray(least.get(k, []), dtype=float) for k in ("N1", "N2")))
        return np.asarray(peaks.get(q, []), dtype=float)

    fig, axes = _ensemble_figure(2, 3)
    fig.subplots_adjust(top=0.86, left=0.09)
    for ax, (q, label, color) in zip(axes, ENSEMBLE_PEAKS):
        v = values(q)
        v = v[np.isfinite(v)]
        ax.set_xlabel(label, fontsize="small")
        ax.grid(True, alpha=0.4)
        level = rounding.get(q)
        if v.size and level is not None and v.max() < level:
            ax.text(0.5, 0.5, f"zero to rounding\n(all below {level:.2g})", transform=ax.transAxes,
                    ha="center", va="center", fontsize="x-small")
            ax.set_xticks([])
            ax.set_yticks([])
        elif v.size:
            ax.hist(v, bins=min(max(int(np.sqrt(v.size)), 5), 50), color=color, alpha=0.8)
            ax.axvline(float(v.mean()), color="k", ls="--", lw=1.0, label=f"mean {v.mean():.4g}")
            ax.legend(loc="best", fontsize="xx-small")
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
            ax.tick_params(labelsize="x-small")
    for ax in axes[::3]:
        ax.set_ylabel("runs")
    head = f"{title}: " if title else ""
    over = f"\nover each run {window}" if window else ""
    fig.suptitle(f"{head}distribution of peak reactions{over}", fontsize="small")
    return fig


def plot_ensemble(
    band_columns: Mapping[str, Any],
    peaks: Mapping[str, Any],
    outdir: str | os.PathLike[str],
    title: str = "",
    runs: int | None = None,
    least: Mapping[str, Any] | None = None,
    rounding: Mapping[str, float] | None = None,
    window: str = "",
    spectra: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write ``ensemble_bands.png`` (:func:`ensemble_bands_figure`), ``ensemble_loads.png``
    (:func:`ensemble_loads_figure`) and ``ensemble_peaks.png``
    (:func:`ensemble_peaks_figure`) into ``outdir``, atomically, and with ``spectra`` the
    pooled load spectra's figures.

    Parameters
    ----------
    band_columns, title, runs, rounding
        As for :func:`ensemble_bands_figure`.
    peaks, least, window
        As for :func:`ensemble_peaks_figure`.
    outdir : str or os.PathLike
        Output directory.
    spectra : Mapping, optional
        The arguments of :func:`gaussopt.output.figures.ensemble_spectra.ensemble_spectra_jobs`
        but ``outdir`` (the pooled exceedance and the runs' DELs), for an ensemble with a
        ``spectra`` section.

    Returns
    -------
    list[pathlib.Path]
        The files, in that order.
    """
    return [write() for _, write in ensemble_jobs(band_columns=band_columns, peaks=peaks, outdir=outdir,
                                                   title=title, runs=runs, least=least, rounding=rounding,
                                                   window=window, spectra=spectra)]


def ensemble_jobs(*, band_columns, peaks, outdir, title="", runs=None, least=None, rounding=None,
                  window="", spectra=None) -> list[tuple[Path, Callable[[], Path]]]:
    """The figures of :func:`plot_ensemble` as jobs (see
    :func:`gaussopt.output.figures.jobs.figure_jobs`): (file, a call without arguments
    that writes it and returns its path), in the order :func:`plot_ensemble` writes them."""
    out = Path(outdir)

    def job(name, make):
        path = out / name
        return path, lambda: save_figure(make(), path, dpi=DPI)

    jobs = [
        job("ensemble_bands.png", lambda: ensemble_bands_figure(band_columns, title, runs, rounding)),
        job("ensemble_loads.png", lambda: ensemble_loads_figure(band_columns, title, runs, rounding)),
        job("ensemble_peaks.png", lambda: ensemble_peaks_figure(peaks, title, least, rounding, window)),
    ]
    if spectra is not None:
        from .ensemble_spectra import ensemble_spectra_jobs

        jobs += ensemble_spectra_jobs(out, **spectra)
    return jobs
