"""What every figure shares: size and resolution, the wheels' names, the check of the
columns, figures with stacked axes, the samples a line needs, the heading marks, the finish
of a figure in the plane, the warm-up of a drawing process and the atomic save.

Figures are built with :class:`matplotlib.figure.Figure` directly, never through
``pyplot``, so nothing in :mod:`gaussopt.output.figures` needs a display or touches pyplot's
global state: it runs headless whatever the backend.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..atomic import atomic_path

__all__ = [
    "DPI",
    "DRAW_BUCKETS",
    "FIGSIZE",
    "HEADING_MARKS",
    "RUN_MARGINS",
    "WHEEL_LABELS",
    "below_rounding",
    "columns_of",
    "draw_indices",
    "finish_plane",
    "heading_mark_indices",
    "heading_triangles",
    "margins_figure",
    "mark_zero_to_rounding",
    "save_figure",
    "stacked_figure",
    "warm_up",
]

FIGSIZE = (6.4, 4.8)
"""Figure size [in]."""
DPI = 110
"""Resolution [dots per inch]: a 704 x 528 pixel PNG."""
HEADING_MARKS = 20
"""Target number of heading marks along the path."""

WHEEL_LABELS = ("wheel 1, right", "wheel 2, left")
"""How the wheels are named in legends (wheel 1 at y1 = -l)."""


def columns_of(columns: Mapping[str, Any], keys: Sequence[str], what: str) -> dict[str, np.ndarray]:
    """The named columns as 1-D float arrays of one common, non-zero length.

    Parameters
    ----------
    columns : Mapping[str, array_like]
        The table's columns.
    keys : sequence of str
        The columns the figure needs.
    what : str
        The figure's name, for the error messages.

    Returns
    -------
    dict[str, numpy.ndarray]
        ``key -> column``, each of shape ``(n,)`` with ``n >= 1``, as float.

    Raises
    ------
    ValueError
        A column is missing, is not 1-D, differs in length from the first, or there is no
        sample.
    """
    missing = [k for k in keys if k not in columns]
    if missing:
        raise ValueError(f"{what}: missing columns {missing!r} (have {sorted(columns)!r})")
    out = {k: np.asarray(columns[k], dtype=float) for k in keys}
    n = out[keys[0]].shape
    for k, v in out.items():
        if v.ndim != 1 or v.shape != n:
            raise ValueError(
                f"{what}: column {k!r}: expected a 1-D array of shape {n} like "
                f"{keys[0]!r}, got shape {v.shape}"
            )
    if n[0] == 0:
        raise ValueError(f"{what}: expected at least one sample, got none")
    return out


def mark_zero_to_rounding(ax: Any, values: np.ndarray, level: float, label: str) -> None:
    """Say on an axis that its quantity is zero: all |values| below the rounding level
    (:func:`gaussopt.output.rounding.rounding_levels`). The axis shows the zero line and the
    note, not the noise."""
    values = np.asarray(values, dtype=float)
    top = float(np.nanmax(np.abs(values))) if np.isfinite(values).any() else 0.0
    ax.axhline(0.0, color="C0", lw=1.2)
    ax.set_ylim(-1.0, 1.0)
    ax.set_yticks([0.0])
    ax.text(0.5, 0.75, f"{label}: zero to rounding\n(|values| <= {top:.2g}, below the level {level:.2g})",
            transform=ax.transAxes, ha="center", va="center", fontsize="x-small")


def below_rounding(values: np.ndarray, level: float | None) -> bool:
    """Whether every finite |value| is at most ``level`` (False without a level)."""
    v = np.abs(np.asarray(values, dtype=float))
    return level is not None and bool(np.isfinite(v).any()) and float(np.nanmax(v)) <= level


def stacked_figure(nrows: int = 1) -> tuple[Figure, Any]:
    """A figure of :data:`FIGSIZE` with ``nrows`` stacked axes sharing x, laid out by
    matplotlib's constrained layout.

    Returns
    -------
    (matplotlib.figure.Figure, axes)
        The figure and its axes (one ``Axes`` when ``nrows == 1``, else an array of them).
    """
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=True)
    return fig, axes


RUN_MARGINS = {"left": 0.125, "right": 0.975, "bottom": 0.095, "top": 0.935, "hspace": 0.08}
"""Fixed margins of the figures ``simulate`` draws (fractions of the 704 x 528 figure):
room for the tick labels and axis labels at this size and font. Matplotlib's constrained
layout measures every text on a first draw, about 40 % of a figure's time."""


def margins_figure(nrows: int = 1) -> tuple[Figure, Any]:
    """A figure of a run (:mod:`.run`, :mod:`.slip`): ``nrows`` stacked axes sharing x, with
    the fixed :data:`RUN_MARGINS` instead of a layout engine.

    Returns
    -------
    (matplotlib.figure.Figure, axes)
        The figure and its axes (one ``Axes`` when ``nrows == 1``, else an array of them).
    """
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    fig.subplots_adjust(**RUN_MARGINS)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=True)
    return fig, axes


DRAW_BUCKETS = 1000
"""Buckets of :func:`draw_indices`: a figure 704 pixels wide has about 560 pixel columns of
axes, so keeping the extremes of 1000 buckets draws what all the samples draw."""


def finish_plane(ax: Any, title: str) -> None:
    """Finish an axes drawn in the plane: equal scales, x and y [m], the title, a grid and
    the legend."""
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")


def draw_indices(n: int, *series: np.ndarray, steps: Sequence[np.ndarray] = (),
                 buckets: int = DRAW_BUCKETS) -> np.ndarray:
    """The samples a line needs to look as it does with all ``n`` samples: the samples cut
    into ``buckets`` runs of equal length, and of each run the first and last sample and
    where each of ``series`` is smallest and largest (so no peak is lost), plus the samples
    on both sides of every change of the ``steps`` series (drawn as steps, their switches
    stay where they are). NaN counts as an extreme, so gaps stay gaps.

    Parameters
    ----------
    n : int
        Number of samples.
    *series : numpy.ndarray
        The drawn values, each of shape ``(n,)``.
    steps : sequence of numpy.ndarray, optional
        Series drawn as steps (``drawstyle='steps-post'``), each ``(n,)``.

    Returns
    -------
    numpy.ndarray
        Sorted, distinct indices in ``[0, n)``; all of them when ``n <= 4 * buckets``
        (at most ``(2 + 2 len(series)) buckets`` plus the switches otherwise).
    """
    if n <= 4 * buckets:
        return np.arange(n)
    size = -(-n // buckets)
    rows = -(-n // size)
    base = np.arange(rows) * size
    keep = [base, np.minimum(base + size - 1, n - 1), np.array([n - 1])]
    for v in series:
        v = np.asarray(v, dtype=float)
        padded = np.concatenate([v, np.full(rows * size - n, v[-1])]).reshape(rows, size)
        keep += [base + np.argmin(padded, axis=1), base + np.argmax(padded, axis=1)]
    for v in steps:
        change = np.flatnonzero(np.asarray(v)[1:] != np.asarray(v)[:-1])
        keep += [change, change + 1]
    return np.unique(np.clip(np.concatenate(keep), 0, n - 1))


def heading_mark_indices(n: int, target: int = HEADING_MARKS) -> np.ndarray:
    """Sample indices of the heading marks: about ``target`` of them, evenly spaced.

    Parameters
    ----------
    n : int
        Number of samples.
    target : int, optional
        Wanted number of marks.

    Returns
    -------
    numpy.ndarray
        Strictly increasing indices in ``[0, n)``, shape ``(min(n, target),)``, the first
        0 and the last ``n - 1``.
    """
    if n <= 0:
        return np.zeros(0, dtype=int)
    return np.unique(np.rint(np.linspace(0, n - 1, min(n, target))).astype(int))


def heading_triangles(x: np.ndarray, y: np.ndarray, psi: np.ndarray, size: float) -> np.ndarray:
    """Isosceles triangles pointing along the heading, centred on (x, y).

    Parameters
    ----------
    x, y : numpy.ndarray
        Centres [m], shape ``(k,)``.
    psi : numpy.ndarray
        Headings [rad], shape ``(k,)``.
    size : float
        Length of a triangle from apex to base [m].

    Returns
    -------
    numpy.ndarray
        The corners [m], shape ``(k, 3, 2)`` (for a ``PolyCollection``).
    """
    # In the platform frame (x1 forward, y1 left): apex ahead, base behind.
    local = size * np.array([[0.6, 0.0], [-0.4, 0.35], [-0.4, -0.35]])
    c, s = np.cos(psi), np.sin(psi)
    wx = x[:, None] + c[:, None] * local[None, :, 0] - s[:, None] * local[None, :, 1]
    wy = y[:, None] + s[:, None] * local[None, :, 0] + c[:, None] * local[None, :, 1]
    return np.stack([wx, wy], axis=-1)


def warm_up() -> None:
    """Draw one small figure with a title, ticks and a legend to memory: the first figure
    of a process loads the fonts and sets up the Agg canvas, which then costs nothing to the
    figures that follow (:mod:`gaussopt.output.figure_process` does this while a run steps)."""
    fig = Figure(figsize=(2.0, 1.5), dpi=40)
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, 1.0], label="warm-up")
    ax.set_title("warm-up")
    ax.set_xlabel("t [s]")
    ax.legend(loc="upper left", fontsize="small")
    fig.savefig(io.BytesIO(), format="png")


def save_figure(fig: Any, path: str | os.PathLike[str], **savefig_kwargs: Any) -> Path:
    """Save a matplotlib figure atomically.

    The figure is saved to a temporary file with the same extension in the target's
    directory and then renamed over ``path``. The format is the extension of ``path``.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure (anything with a matplotlib-compatible ``savefig``).
    path : str or os.PathLike
        Output file, e.g. ``runs/seed_turn/path.png``; its directory is created if missing.
    **savefig_kwargs
        Passed to ``fig.savefig`` (e.g. ``dpi``); ``format`` is taken from ``path``.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    target = Path(path)
    fmt = target.suffix.lstrip(".").lower()
    if not fmt:
        raise ValueError(f"{path}: expected a file name with an extension (.png, .pdf, .svg)")
    with atomic_path(target) as tmp:
        fig.savefig(tmp, format=fmt, **savefig_kwargs)
    return target
