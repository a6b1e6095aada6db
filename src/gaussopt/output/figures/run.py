"""The figures of a run: the path of A in the plane, the speeds, the motor currents and
voltages (and, with a road or a slip model, :mod:`.road` and :mod:`.slip`).

The functions take the run's columns, a mapping with (some of) the keys
``t, x, y, psi, V, Omega, i1, i2, U1, U2``, each a 1-D array of shape ``(nt,)`` in SI
units and radians (the columns of ``trajectory.csv``):

* ``t`` [s]; ``x, y`` [m]: world position of A, the midpoint of the driving axle;
  ``psi`` [rad]: heading, counter-clockwise from the world x axis;
* ``V`` [m/s], ``Omega`` [rad/s]: the pseudo-velocities of eq. 4;
* ``i1, i2`` [A]: armature currents; ``U1, U2`` [V]: motor voltages, each held from its
  sample's time until the next one.

Wheel 1 is the right-hand wheel (at y1 = -l, spin rate (V + l Omega)/r), wheel 2 the
left-hand one.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from .common import (
    DPI, WHEEL_LABELS, below_rounding, columns_of, draw_indices, finish_plane, heading_mark_indices,
    heading_triangles, margins_figure, mark_zero_to_rounding, save_figure,
)
from .road import plot_road
from .slip import plot_slip

__all__ = [
    "electrical_figure",
    "path_figure",
    "plot_electrical",
    "plot_path",
    "plot_run",
    "plot_speeds",
    "run_figures",
    "run_jobs",
    "speeds_figure",
]


def _time_span(columns: Mapping[str, Any]) -> tuple[float, float]:
    """(first, last) time [s] of the run, (0, 0) without a ``t`` column."""
    t = np.asarray(columns.get("t", [0.0]), dtype=float).ravel()
    return (float(t[0]), float(t[-1])) if t.size else (0.0, 0.0)


def path_figure(columns: Mapping[str, Any]) -> Figure:
    """The path of A in the plane with heading marks, start and end (like the seed's
    Fig. 2a).

    Parameters
    ----------
    columns : Mapping[str, array_like]
        Needs ``x, y`` [m] and ``psi`` [rad], each of shape ``(nt,)``.

    Returns
    -------
    matplotlib.figure.Figure
        One axes, equal aspect, x [m] and y [m]. About
        :data:`gaussopt.output.figures.common.HEADING_MARKS` triangles pointing along the
        heading psi mark the platform's orientation along the way.
    """
    c = columns_of(columns, ("x", "y", "psi"), "plot_path")
    x, y, psi = c["x"], c["y"], c["psi"]
    fig, ax = margins_figure()
    drawn = draw_indices(x.size, x, y)
    ax.plot(x[drawn], y[drawn], color="C0", lw=1.5, label="path of A")

    finite = np.isfinite(x) & np.isfinite(y)
    extent = 0.0
    if finite.any():
        extent = float(max(np.ptp(x[finite]), np.ptp(y[finite])))
    size = 0.04 * extent if extent > 0.0 else 0.05  # [m]
    idx = heading_mark_indices(x.size)
    ok = idx[np.isfinite(x[idx]) & np.isfinite(y[idx]) & np.isfinite(psi[idx])]
    if ok.size:
        tris = PolyCollection(
            heading_triangles(x[ok], y[ok], psi[ok], size),
            facecolors="C1", edgecolors="k", linewidths=0.5, alpha=0.8,
            label="heading", zorder=3,
        )
        ax.add_collection(tris)
    t0, t1 = _time_span(columns)
    # start: a hollow ring drawn over the end square, so both show on a closed path
    ax.plot(
        x[0], y[0], "o", color="C2", ms=11, mfc="none", mew=2.0,
        label=f"start (t = {t0:.4g} s)", zorder=5,
    )
    ax.plot(x[-1], y[-1], "s", color="C3", ms=6, label=f"end (t = {t1:.4g} s)", zorder=4)

    finish_plane(ax, "Path of the axle midpoint A")
    return fig


YAW_ROUNDING = 1e-9
"""A yaw rate [rad/s] below YAW_ROUNDING times the run's largest speed [m/s] (per metre) is
rounding, not a turn (:func:`speeds_figure`)."""


def speeds_figure(columns: Mapping[str, Any]) -> Figure:
    """Speed V(t) and yaw rate Omega(t) in two stacked axes (like the seed's Fig. 3).

    Parameters
    ----------
    columns : Mapping[str, array_like]
        Needs ``t`` [s], ``V`` [m/s] and ``Omega`` [rad/s], each of shape ``(nt,)``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = columns_of(columns, ("t", "V", "Omega"), "plot_speeds")
    fig, (ax_v, ax_w) = margins_figure(2)
    t = c["t"]
    dv, dw = draw_indices(t.size, c["V"]), draw_indices(t.size, c["Omega"])
    ax_v.plot(t[dv], c["V"][dv], color="C0", label="V (speed of A)")
    ax_v.set_ylabel("V [m/s]")
    ax_v.set_title("Speed and yaw rate")
    # a yaw rate below 1e-9 of the speed over a metre is rounding (a straight run's 1e-19
    # rad/s): the axis says so instead of drawing the noise
    omega_level = YAW_ROUNDING * max(float(np.nanmax(np.abs(c["V"]))) if np.isfinite(c["V"]).any() else 0.0, 1e-300)
    if below_rounding(c["Omega"], omega_level):
        mark_zero_to_rounding(ax_w, c["Omega"], omega_level, "Omega")
    else:
        ax_w.plot(t[dw], c["Omega"][dw], color="C1", label="Omega (yaw rate)")
    ax_w.set_ylabel("Omega [rad/s]")
    ax_w.set_xlabel("t [s]")
    for ax in (ax_v, ax_w):
        ax.grid(True, alpha=0.4)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small")
    return fig


def electrical_figure(columns: Mapping[str, Any]) -> Figure:
    """Armature currents i1, i2 and motor voltages U1, U2 against time, stacked.

    Parameters
    ----------
    columns : Mapping[str, array_like]
        Needs ``t`` [s], ``i1, i2`` [A] and ``U1, U2`` [V], each of shape ``(nt,)``. The
        voltages are drawn as steps, each value held until the next sample
        (``drawstyle='steps-post'``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = columns_of(columns, ("t", "i1", "i2", "U1", "U2"), "plot_electrical")
    fig, (ax_i, ax_u) = margins_figure(2)
    t = c["t"]
    for k, (color, style) in enumerate((("C0", "-"), ("C1", "--")), start=1):
        di = draw_indices(t.size, c[f"i{k}"])
        du = draw_indices(t.size, c[f"U{k}"], steps=(c[f"U{k}"],))
        ax_i.plot(t[di], c[f"i{k}"][di], color=color, ls=style, label=f"i{k} ({WHEEL_LABELS[k - 1]})")
        ax_u.plot(
            t[du], c[f"U{k}"][du], color=color, ls=style, drawstyle="steps-post",
            label=f"U{k} ({WHEEL_LABELS[k - 1]})",
        )
    ax_i.set_ylabel("current [A]")
    ax_i.set_title("Motor currents and voltages")
    ax_u.set_ylabel("voltage [V]")
    ax_u.set_xlabel("t [s]")
    for ax in (ax_i, ax_u):
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best", fontsize="small")
    return fig


def plot_path(columns: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write :func:`path_figure` to ``path`` (format from its extension), atomically.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(path_figure(columns), path, dpi=DPI)


def plot_speeds(columns: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write :func:`speeds_figure` to ``path`` (format from its extension), atomically.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(speeds_figure(columns), path, dpi=DPI)


def plot_electrical(columns: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write :func:`electrical_figure` to ``path`` (format from its extension), atomically.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(electrical_figure(columns), path, dpi=DPI)


def plot_run(columns: Mapping[str, Any], outdir: str | os.PathLike[str]) -> list[Path]:
    """Write the figures of a run into ``outdir`` (created if missing), atomically.

    Parameters
    ----------
    columns : Mapping[str, array_like]
        The run's columns (see the module docstring), each of shape ``(nt,)``.
    outdir : str or os.PathLike
        Output directory.

    Returns
    -------
    list[pathlib.Path]
        ``[outdir/path.png, outdir/speeds.png, outdir/electrical.png]``, then
        ``outdir/road.png`` with a ``z`` column and ``outdir/slip.png`` with a
        ``v_slip_lat`` column (:func:`run_figures`).
    """
    return [write() for _, write in run_jobs(columns, outdir)]


def run_figures(columns: Mapping[str, Any], outdir: str | os.PathLike[str]) -> list[tuple[Path, Any]]:
    """The figures :func:`plot_run` writes for these columns.

    Parameters
    ----------
    columns : Mapping[str, array_like]
        The run's columns.
    outdir : str or os.PathLike
        Output directory.

    Returns
    -------
    list[tuple[pathlib.Path, callable]]
        (file, function) pairs in order, each function called as ``function(columns,
        file)``: the path, the speeds, the electrical figure, then the road figure with a
        ``z`` column and the slip figure with a ``v_slip_lat`` column.
    """
    out = Path(outdir)
    jobs: list[tuple[Path, Any]] = [(out / "path.png", plot_path), (out / "speeds.png", plot_speeds),
                                    (out / "electrical.png", plot_electrical)]
    if "z" in columns:
        jobs.append((out / "road.png", plot_road))
    if "v_slip_lat" in columns:
        jobs.append((out / "slip.png", plot_slip))
    return jobs


def run_jobs(columns: Mapping[str, Any], outdir: str | os.PathLike[str]) -> list[tuple[Path, Callable[[], Path]]]:
    """:func:`plot_run`'s figures as jobs (see :func:`gaussopt.output.figures.jobs.figure_jobs`).

    Returns
    -------
    list[tuple[pathlib.Path, callable]]
        (file, a call without arguments that writes it and returns its path), in the order
        of :func:`run_figures`.
    """
    return [(path, functools.partial(draw, columns, path)) for path, draw in run_figures(columns, outdir)]
