"""The figures of an identification from a measured log (``gaussopt identify``): the
measured columns against the fitted model, the residuals against the noise, and the
reactions along the fitted trajectory.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .common import DPI, FIGSIZE, columns_of, save_figure
from .reactions import plot_reactions

__all__ = [
    "IDENTIFY_LABELS",
    "IDENTIFY_PANEL_HEIGHT",
    "identify_fit_figure",
    "identify_residuals_figure",
    "plot_identify",
]

IDENTIFY_LABELS = {
    "x": "x [m]", "y": "y [m]", "psi": "psi [rad]", "V": "V [m/s]", "Omega": "Omega [rad/s]",
    "phi1": "phi1 [rad]", "phi2": "phi2 [rad]", "phi1dot": "phi1' [rad/s]", "phi2dot": "phi2' [rad/s]",
    "i1": "i1 [A]", "i2": "i2 [A]",
}
"""Axis labels of the measured columns."""
IDENTIFY_PANEL_HEIGHT = 1.25
"""Height of one column's panel [in] (the figures grow with the number of columns)."""


def _identify_figure(n: int) -> tuple[Figure, list]:
    """A figure of ``n`` stacked panels sharing t, :data:`IDENTIFY_PANEL_HEIGHT` each."""
    fig = Figure(figsize=(FIGSIZE[0], max(FIGSIZE[1], 0.8 + IDENTIFY_PANEL_HEIGHT * n)), dpi=DPI, layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def identify_fit_figure(columns: Mapping[str, Any], measured: Sequence[str]) -> Figure:
    """Measured against fitted, one panel per measured column.

    Parameters
    ----------
    columns : Mapping[str, array_like]
        The columns of an identify folder's ``trajectory.csv``: ``t`` (nt,) [s], the fitted
        columns and, for each measured column c, ``c_measured`` (NaN: no sample), in the
        units of :data:`IDENTIFY_LABELS`.
    measured : sequence of str
        The measured columns, one panel each.

    Returns
    -------
    matplotlib.figure.Figure
    """
    keys = ["t", *measured, *(f"{c}_measured" for c in measured)]
    col = columns_of(columns, keys, "identify_fit_figure")
    fig, axes = _identify_figure(len(measured))
    t = col["t"]
    for ax, c in zip(axes, measured):
        ax.plot(t, col[f"{c}_measured"], ".", ms=2.0, color="0.55", label="measured")
        ax.plot(t, col[c], "-", lw=1.1, color="C0", label="fitted model")
        ax.set_ylabel(IDENTIFY_LABELS.get(c, c))
        ax.grid(True, alpha=0.4)
    axes[0].legend(loc="best", fontsize="small")
    axes[0].set_title("Measured and fitted (the model driven by the logged voltages)")
    axes[-1].set_xlabel("t [s]")
    return fig


def identify_residuals_figure(columns: Mapping[str, Any], measured: Sequence[str],
                              noise: Mapping[str, float]) -> Figure:
    """The residuals (fitted - measured) of each measured column, in its unit, with the
    band of +-1 noise std that weights it.

    Parameters
    ----------
    columns, measured
        As for :func:`identify_fit_figure`.
    noise : Mapping[str, float]
        Column -> the noise standard deviation [its unit] (a missing one draws no band).

    Returns
    -------
    matplotlib.figure.Figure
    """
    keys = ["t", *measured, *(f"{c}_measured" for c in measured)]
    col = columns_of(columns, keys, "identify_residuals_figure")
    fig, axes = _identify_figure(len(measured))
    t = col["t"]
    for ax, c in zip(axes, measured):
        r = col[c] - col[f"{c}_measured"]
        sd = float(noise.get(c, np.nan))
        if np.isfinite(sd):
            ax.axhspan(-sd, sd, color="C1", alpha=0.15, lw=0, label="+-1 noise std")
        ax.plot(t, r, ".", ms=2.0, color="C3", label="fitted - measured")
        ax.axhline(0.0, color="0.3", lw=0.6)
        ax.set_ylabel(IDENTIFY_LABELS.get(c, c))
        ax.grid(True, alpha=0.4)
    axes[0].legend(loc="upper right", fontsize="small", ncols=2)
    axes[0].set_title("Residuals")
    axes[-1].set_xlabel("t [s]")
    return fig


def plot_identify(columns: Mapping[str, Any], reac_columns: Mapping[str, Any], measured: Sequence[str],
                  noise: Mapping[str, float], outdir: str | os.PathLike[str],
                  rounding: Mapping[str, float] | None = None) -> list[Path]:
    """Write the figures of an identification into ``outdir``: ``fit.png``
    (:func:`identify_fit_figure`), ``residuals.png`` (:func:`identify_residuals_figure`) and
    ``reactions.png`` (:func:`gaussopt.output.figures.reactions.reactions_figure` along
    the fitted trajectory), atomically.

    Parameters
    ----------
    columns, measured, noise
        As for :func:`identify_residuals_figure`.
    reac_columns : Mapping[str, array_like]
        The columns of the fit's ``reactions.csv``.
    outdir : str or os.PathLike
        Output directory.
    rounding : Mapping[str, float], optional
        The rounding levels of the reactions (:func:`gaussopt.output.rounding.rounding_levels`):
        a reaction below its level is marked zero to rounding in ``reactions.png``.

    Returns
    -------
    list[pathlib.Path]
        The three files, in that order.
    """
    out = Path(outdir)
    return [
        save_figure(identify_fit_figure(columns, measured), out / "fit.png", dpi=DPI),
        save_figure(identify_residuals_figure(columns, measured, noise), out / "residuals.png", dpi=DPI),
        plot_reactions(columns, reac_columns, out / "reactions.png", rounding=rounding),
    ]
