"""The figures of the constraint reactions and of Gauss's measure of constraint Z (eq. 18).

They take the columns of ``reactions.csv`` (names, units and sign conventions in
:mod:`gaussopt.simulation.reactions`) and, for the stuck intervals, ``t, stuck1, stuck2``
of ``trajectory.csv``. Wheel 1 is the right-hand wheel, wheel 2 the left-hand one.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .common import DPI, WHEEL_LABELS, below_rounding, columns_of, mark_zero_to_rounding, save_figure

__all__ = [
    "EPS",
    "GAUSS_FIGSIZE",
    "MIN_SPAN_FRACTION",
    "REACTIONS_FIGSIZE",
    "gauss_figure",
    "plot_gauss",
    "plot_reactions",
    "reactions_figure",
    "stuck_intervals",
]

REACTIONS_FIGSIZE = (8.0, 11.0)
"""Size of the reactions figure [in]: five stacked panels, legends to the right."""
GAUSS_FIGSIZE = (8.0, 5.6)
"""Size of the Gauss Z figure [in]."""
MIN_SPAN_FRACTION = 0.004
"""Stuck intervals shorter than this fraction of the time span are drawn this wide, so
that a stick of a few steps stays visible."""
EPS = float(np.finfo(float).eps)
"""Machine epsilon of a double [-], drawn for reference on the relative difference of eq. 18."""


def stuck_intervals(t: np.ndarray, stuck: np.ndarray) -> list[tuple[float, float]]:
    """The time intervals during which a wheel is stuck, from its per-sample flags.

    A flag at sample k means "stuck from t[k]" and holds until the next sample (the same
    step-post reading as the voltages): a run of flags k..j gives ``(t[k], t[j + 1])``,
    or ``(t[k], t[-1])`` when it lasts to the end.

    Parameters
    ----------
    t : (nt,) array
        Times [s], increasing.
    stuck : (nt,) array
        1 (or True) while the wheel is held by static rolling friction, else 0.

    Returns
    -------
    list of (t_start, t_end) [s].
    """
    t = np.asarray(t, dtype=float)
    flag = np.asarray(stuck, dtype=float) > 0.5
    if not flag.any():
        return []
    edges = np.diff(np.concatenate(([0], flag.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    last = t.size - 1
    return [(float(t[a]), float(t[min(b, last)])) for a, b in zip(starts, stops)]


def _legend_right(ax: Any) -> None:
    """The legend of ``ax`` outside it, to the right of its top (none for an axis without
    labelled lines, e.g. one that says its quantity is zero to rounding)."""
    if not ax.get_legend_handles_labels()[1]:
        return
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0.0)


def _lateral_panel(ax: Any, t: np.ndarray, c: Mapping[str, np.ndarray], level: float | None) -> None:
    """``F_lat`` and its shares, or "zero to rounding" when all are below ``level`` [N]."""
    if below_rounding(np.concatenate([c["F_lat"], c["F_lat1"], c["F_lat2"]]), level):
        mark_zero_to_rounding(ax, np.concatenate([c["F_lat"], c["F_lat1"], c["F_lat2"]]), level, "F_lat")
        return
    ax.plot(t, c["F_lat"], color="0.55", lw=3.2, label="F_lat (total)")
    for k, style in ((1, "-"), (2, "--")):
        ax.plot(t, c[f"F_lat{k}"], color=f"C{k - 1}", ls=style, lw=1.0,
                label=f"F_lat{k} ({WHEEL_LABELS[k - 1]})")


def _moment_panel(ax: Any, t: np.ndarray, m12: np.ndarray, level: float | None) -> None:
    """``M12``, or "zero to rounding" when it is below ``level`` [N m]."""
    if below_rounding(m12, level):
        mark_zero_to_rounding(ax, m12, level, "M12")
    else:
        ax.plot(t, m12, color="C2", label="M12 (about A, ccw +)")


def reactions_figure(traj_columns: Mapping[str, Any], reac_columns: Mapping[str, Any],
                     rounding: Mapping[str, float] | None = None) -> Figure:
    """The constraint reactions against time, in five stacked panels.

    1. traction forces of the ground on the wheels ``F_trac1, F_trac2`` [N] (along the
       heading, positive forward);
    2. the ground's lateral force on the axle ``F_lat`` [N] (positive to the left, +y1)
       and its shares ``F_lat1, F_lat2``;
    3. the wheels' resultant force on the platform at A (eq. 19), platform frame:
       ``R12_x, R12_y`` and ``|R12| = hypot(R12_x, R12_y)`` [N];
    4. its moment about A ``M12`` [N m] (counter-clockwise positive);
    5. the rolling friction moments ``M_fr1, M_fr2`` [N m] (eq. 16) with the intervals
       where each wheel is stuck shaded (see :func:`stuck_intervals`; intervals shorter
       than :data:`MIN_SPAN_FRACTION` of the run are widened to stay visible).

    Parameters
    ----------
    traj_columns : Mapping[str, array_like]
        Needs ``t`` [s] and ``stuck1, stuck2`` (the columns of ``trajectory.csv``).
    reac_columns : Mapping[str, array_like]
        Needs ``t, F_trac1, F_trac2, F_lat, F_lat1, F_lat2, R12_x, R12_y, M12, M_fr1,
        M_fr2`` (the columns of ``reactions.csv``), of the same length.
    rounding : Mapping[str, float], optional
        Quantity -> the level [its unit] below which it is rounding
        (:func:`gaussopt.output.rounding.rounding_levels`): the ``F_lat`` and ``M12``
        panels of a run where they stay below it say "zero to rounding" instead of drawing
        the noise.

    Returns
    -------
    matplotlib.figure.Figure
    """
    tr = columns_of(traj_columns, ("t", "stuck1", "stuck2"), "plot_reactions")
    keys = ("t", "F_trac1", "F_trac2", "F_lat", "F_lat1", "F_lat2",
            "R12_x", "R12_y", "M12", "M_fr1", "M_fr2")
    c = columns_of(reac_columns, keys, "plot_reactions")
    if tr["t"].shape != c["t"].shape:
        raise ValueError(
            f"plot_reactions: trajectory has {tr['t'].size} samples, reactions {c['t'].size}"
        )
    t = c["t"]
    fig = Figure(figsize=REACTIONS_FIGSIZE, dpi=DPI, layout="constrained")
    ax_tr, ax_lat, ax_r, ax_m, ax_fr = fig.subplots(5, 1, sharex=True)
    fig.suptitle("Constraint reactions")

    for k, style in ((1, "-"), (2, "--")):
        ax_tr.plot(t, c[f"F_trac{k}"], color=f"C{k - 1}", ls=style,
                   label=f"F_trac{k} ({WHEEL_LABELS[k - 1]})")
    ax_tr.set_ylabel("traction [N]")
    ax_tr.set_title("Ground on wheels, along the heading (+ forward)", fontsize="medium")

    rounding = rounding or {}
    _lateral_panel(ax_lat, t, c, rounding.get("F_lat"))
    ax_lat.set_ylabel("lateral [N]")
    ax_lat.set_title("Ground on the axle, across the heading (+ left)", fontsize="medium")

    ax_r.plot(t, np.hypot(c["R12_x"], c["R12_y"]), color="0.55", lw=3.2, label="|R12|")
    ax_r.plot(t, c["R12_x"], color="C0", label="R12_x (forward)")
    ax_r.plot(t, c["R12_y"], color="C1", ls="--", label="R12_y (left)")
    ax_r.set_ylabel("force [N]")
    ax_r.set_title("Wheels on the platform at A (eq. 19), platform frame", fontsize="medium")

    _moment_panel(ax_m, t, c["M12"], rounding.get("M12"))
    ax_m.set_ylabel("moment [N m]")

    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    shade = (("C0", "//"), ("C1", "\\\\"))
    for k in (1, 2):
        color, hatch = shade[k - 1]
        for n_iv, (a, b) in enumerate(stuck_intervals(tr["t"], tr[f"stuck{k}"])):
            if b - a < MIN_SPAN_FRACTION * span:
                b = a + MIN_SPAN_FRACTION * span
            ax_fr.axvspan(a, b, facecolor=color, alpha=0.18, hatch=hatch, edgecolor=color,
                          lw=0.0, label=f"wheel {k} stuck" if n_iv == 0 else None)
        ax_fr.plot(t, c[f"M_fr{k}"], color=f"C{k - 1}", ls="-" if k == 1 else "--",
                   label=f"M_fr{k} ({WHEEL_LABELS[k - 1]})")
    ax_fr.set_ylabel("friction [N m]")
    ax_fr.set_title("Rolling friction moments (eq. 16), stuck intervals shaded",
                    fontsize="medium")
    ax_fr.set_xlabel("t [s]")

    for ax in (ax_tr, ax_lat, ax_r, ax_m, ax_fr):
        ax.grid(True, alpha=0.4)
        ax.axhline(0.0, color="0.5", lw=0.6, zorder=0)
        _legend_right(ax)
    return fig


def gauss_figure(reac_columns: Mapping[str, Any]) -> Figure:
    """Gauss's measure of constraint Z(t) and the two sides of eq. 18.

    The upper panel overlays Z, the value of the step QP's objective at its minimum, and
    ``Z_eq18 = 1/2 sum R_i^2 / m_i`` from the constraint forces (log axis). The lower
    panel shows their relative difference ``|Z - Z_eq18| / |Z|`` on a log axis, with
    machine epsilon for reference; samples where Z = 0 (no constraint force, for
    instance at rest) or the difference is exactly 0 cannot be drawn there and are
    counted in the legend.

    Parameters
    ----------
    reac_columns : Mapping[str, array_like]
        Needs ``t`` [s] and ``Z, Z_eq18`` [N^2/kg] (columns of ``reactions.csv``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = columns_of(reac_columns, ("t", "Z", "Z_eq18"), "plot_gauss")
    t, Z, Z18 = c["t"], c["Z"], c["Z_eq18"]
    fig = Figure(figsize=GAUSS_FIGSIZE, dpi=DPI, layout="constrained")
    ax_z, ax_d = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    fig.suptitle("Gauss's measure of constraint Z and eq. 18")

    pos = (Z > 0) & (Z18 > 0)
    ax_z.plot(t, np.where(Z > 0, Z, np.nan), color="C0", lw=2.6, alpha=0.7,
              label="Z (QP objective at the minimum)")
    ax_z.plot(t, np.where(Z18 > 0, Z18, np.nan), color="C3", ls="--", lw=1.1,
              label="Z_eq18 = 1/2 sum R_i^2/m_i")
    if pos.any():
        ax_z.set_yscale("log")
    ax_z.set_ylabel("Z [N^2/kg]")

    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(Z - Z18) / np.abs(Z)
    shown = np.isfinite(rel) & (rel > 0)
    hidden = int(rel.size - shown.sum())
    label = "|Z - Z_eq18| / |Z|"
    if hidden:
        label += f" ({hidden} of {rel.size} samples exactly 0 or Z = 0, not shown)"
    ax_d.plot(t[shown], rel[shown], ".", color="C2", ms=1.5, label=label)
    ax_d.axhline(EPS, color="0.3", ls=":", lw=1.0, label=f"machine epsilon {EPS:.2g}")
    ax_d.set_yscale("log")
    if shown.any():  # room above the data for the legend
        low, high = min(float(rel[shown].min()), EPS), max(float(rel[shown].max()), EPS)
        ax_d.set_ylim(low / 3.0, high * 300.0)
    ax_d.set_ylabel("relative difference [-]")
    ax_d.set_xlabel("t [s]")
    ax_z.legend(loc="best", fontsize="small")
    ax_d.legend(loc="upper right", fontsize="small", ncols=2 if hidden == 0 else 1)
    for ax in (ax_z, ax_d):
        ax.grid(True, which="major", alpha=0.4)
    return fig


def plot_reactions(
    traj_columns: Mapping[str, Any], reac_columns: Mapping[str, Any], path: str | os.PathLike[str],
    rounding: Mapping[str, float] | None = None,
) -> Path:
    """Write :func:`reactions_figure` to ``path`` (format from its extension), atomically
    (``rounding``: as there).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(reactions_figure(traj_columns, reac_columns, rounding), path, dpi=DPI)


def plot_gauss(reac_columns: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write :func:`gauss_figure` to ``path`` (format from its extension), atomically.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(gauss_figure(reac_columns), path, dpi=DPI)
