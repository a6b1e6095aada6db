"""The figures of a voltage optimisation (``gaussopt optimize``): the optimised path of A
against the target with the simulator's replay, the voltage knots, the currents on the
collocation grid and the lateral force against the no-skid limit.

Wheel 1 is the right-hand wheel, wheel 2 the left-hand one.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from .common import (
    DPI, WHEEL_LABELS, columns_of, finish_plane, heading_mark_indices, heading_triangles, save_figure,
    stacked_figure,
)

__all__ = [
    "currents_figure",
    "lateral_force_figure",
    "optimization_jobs",
    "optimization_path_figure",
    "plot_optimization",
    "voltages_figure",
]


def optimization_path_figure(
    columns: Mapping[str, Any],
    target_xy: np.ndarray | None = None,
    replay: Mapping[str, Any] | None = None,
) -> Figure:
    """The optimised path of A against the target, with the exact simulator's replay.

    Parameters
    ----------
    columns : Mapping[str, array_like]
        The collocation trajectory: ``x, y`` [m], ``psi`` [rad] and ``x_ref, y_ref`` [m]
        (the target at the same times), each of shape ``(n,)``.
    target_xy : (m, 2) array, optional
        The whole target path, densely sampled [m] (drawn instead of ``x_ref, y_ref``).
    replay : Mapping[str, array_like], optional
        The replay's columns (``x, y`` [m]).

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = columns_of(columns, ("x", "y", "psi"), "plot_optimization_path")
    fig, ax = stacked_figure()
    if target_xy is not None:
        txy = np.asarray(target_xy, dtype=float)
        ax.plot(txy[:, 0], txy[:, 1], color="0.6", lw=4.0, alpha=0.6, label="target")
    elif "x_ref" in columns:
        ax.plot(columns["x_ref"], columns["y_ref"], color="0.6", lw=4.0, alpha=0.6, label="target")
    ax.plot(c["x"], c["y"], color="C0", lw=1.6, label="optimised (collocation)")
    if replay is not None:
        r = columns_of(replay, ("x", "y"), "plot_optimization_path")
        ax.plot(r["x"], r["y"], color="C3", lw=1.0, ls="--", label="replay (simulator, dt = 1 ms)")
    x, y, psi = c["x"], c["y"], c["psi"]
    extent = float(max(np.ptp(x), np.ptp(y))) if x.size > 1 else 0.0
    idx = heading_mark_indices(x.size)
    ax.add_collection(PolyCollection(
        heading_triangles(x[idx], y[idx], psi[idx], 0.04 * extent if extent > 0 else 0.05),
        facecolors="C1", edgecolors="k", linewidths=0.5, alpha=0.8, label="heading", zorder=3,
    ))
    ax.plot(x[0], y[0], "o", color="C2", ms=11, mfc="none", mew=2.0, label="start", zorder=5)
    ax.plot(x[-1], y[-1], "s", color="C3", ms=6, label="end", zorder=4)
    finish_plane(ax, "Optimised path of A against the target")
    return fig


def voltages_figure(
    knots: Mapping[str, Any], hold: str = "linear", bound: float | None = None
) -> Figure:
    """The optimised voltage knots U1, U2 against time.

    Parameters
    ----------
    knots : Mapping[str, array_like]
        ``t`` [s], ``U1, U2`` [V] (the rows of ``voltages.csv``), shape ``(m,)``.
    hold : {"linear", "zero_order"}
        Straight lines between the knots, or steps.
    bound : float, optional
        The voltage bound [V], drawn as dotted lines.

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = columns_of(knots, ("t", "U1", "U2"), "plot_voltages")
    fig, ax = stacked_figure()
    style = "default" if hold == "linear" else "steps-post"
    for k, (color, ls) in enumerate((("C0", "-"), ("C1", "--")), start=1):
        ax.plot(c["t"], c[f"U{k}"], color=color, ls=ls, drawstyle=style, marker=".", ms=3,
                label=f"U{k} ({WHEEL_LABELS[k - 1]})")
    if bound is not None:
        for b in (bound, -bound):
            ax.axhline(b, color="0.4", ls=":", lw=1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("voltage [V]")
    ax.set_title(f"Optimised motor voltages ({hold.replace('_', '-')} hold)")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")
    return fig


def currents_figure(columns: Mapping[str, Any], bound: float | None = None) -> Figure:
    """The armature currents i1, i2 on the collocation grid.

    Parameters
    ----------
    columns : Mapping[str, array_like]
        ``t`` [s], ``i1, i2`` [A], shape ``(n,)``.
    bound : float, optional
        The current bound [A], drawn as dotted lines.

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = columns_of(columns, ("t", "i1", "i2"), "plot_currents")
    fig, ax = stacked_figure()
    for k, (color, ls) in enumerate((("C0", "-"), ("C1", "--")), start=1):
        ax.plot(c["t"], c[f"i{k}"], color=color, ls=ls, label=f"i{k} ({WHEEL_LABELS[k - 1]})")
    if bound is not None:
        for b in (bound, -bound):
            ax.axhline(b, color="0.4", ls=":", lw=1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("current [A]")
    ax.set_title("Motor currents (collocation grid)")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")
    return fig


def lateral_force_figure(t: np.ndarray, F_lat: np.ndarray, limit: float) -> Figure:
    """The ground's lateral force on the axle at the collocated points, with the no-skid
    limit mu (N1 + N2).

    Parameters
    ----------
    t : numpy.ndarray
        Times of the collocated points [s], shape ``(n,)``.
    F_lat : numpy.ndarray
        Lateral force [N], + to the left, shape ``(n,)``.
    limit : float
        The no-skid limit mu (N1 + N2) [N].

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = stacked_figure()
    ax.plot(t, F_lat, ".-", color="C2", ms=3, label="F_lat (from the QP multipliers)")
    for b in (limit, -limit):
        ax.axhline(b, color="C3", ls=":", lw=1.2)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("lateral force [N]")
    ax.set_title(f"Lateral force and the no-skid limit +-{limit:.4g} N")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")
    return fig


def plot_optimization(
    columns: Mapping[str, Any],
    knots: Mapping[str, Any],
    outdir: str | os.PathLike[str],
    *,
    hold: str = "linear",
    target_xy: np.ndarray | None = None,
    replay: Mapping[str, Any] | None = None,
    voltage_bound: float | None = None,
    current_bound: float | None = None,
    lateral: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write the figures of an optimisation into ``outdir``: ``path.png`` (against the
    target), ``voltages.png``, ``currents.png`` and, with ``lateral`` (``t, F_lat,
    limit``), ``lateral_force.png``.

    Returns
    -------
    list[pathlib.Path]
        The files written, in that order.
    """
    return [write() for _, write in optimization_jobs(
        columns=columns, knots=knots, outdir=outdir, hold=hold, target_xy=target_xy, replay=replay,
        voltage_bound=voltage_bound, current_bound=current_bound, lateral=lateral)]


def optimization_jobs(*, columns, knots, outdir, hold="linear", target_xy=None, replay=None,
                       voltage_bound=None, current_bound=None, lateral=None) -> list[tuple[Path, Callable[[], Path]]]:
    """:func:`plot_optimization`'s figures as jobs (see
    :func:`gaussopt.output.figures.jobs.figure_jobs`): (file, a call without arguments
    that writes it and returns its path), in the order :func:`plot_optimization` writes
    them."""
    out = Path(outdir)

    def job(name, make):
        return out / name, lambda: save_figure(make(), out / name, dpi=DPI)

    jobs = [
        job("path.png", lambda: optimization_path_figure(columns, target_xy, replay)),
        job("voltages.png", lambda: voltages_figure(knots, hold, voltage_bound)),
        job("currents.png", lambda: currents_figure(columns, current_bound)),
    ]
    if lateral is not None:
        jobs.append(job("lateral_force.png", lambda: lateral_force_figure(
            np.asarray(lateral["t"]), np.asarray(lateral["F_lat"]), float(lateral["limit"]))))
    return jobs
