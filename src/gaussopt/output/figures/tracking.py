"""The figures of closed-loop tracking (``gaussopt track``): the paths of the closed and
the open loop against the target, the tracking error, the motor voltages against the
plan's, the controller's solve times, and the distribution of the errors over an ensemble
of realisations (``gaussopt track --runs``).

Wheel 1 is the right-hand wheel, wheel 2 the left-hand one.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .common import DPI, FIGSIZE, WHEEL_LABELS, columns_of, finish_plane, save_figure, stacked_figure

__all__ = [
    "control_voltages_figure",
    "plot_track_ensemble",
    "plot_tracking",
    "solve_times_figure",
    "track_ensemble_figure",
    "tracking_error_figure",
    "tracking_path_figure",
]


def _log_floor(values: np.ndarray, floor: float = 1e-6) -> np.ndarray:
    """Values for a log axis: at least ``floor`` (a zero error would drop out)."""
    return np.maximum(np.asarray(values, dtype=float), floor)


def tracking_path_figure(
    closed: Mapping[str, Any], open_loop: Mapping[str, Any] | None = None,
    target_xy: np.ndarray | None = None, controller: str = "",
) -> Figure:
    """The closed loop's path of A and the open loop's against the target.

    Parameters
    ----------
    closed, open_loop : Mapping[str, array_like]
        ``x, y`` [m] (and ``x_ref, y_ref``, the target at the plan's timing), (n,).
    target_xy : (m, 2) array, optional
        The whole target, densely sampled [m] (drawn instead of ``x_ref, y_ref``).
    controller : str, optional
        The controller's name, for the legend.

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = columns_of(closed, ("x", "y"), "tracking_path_figure")
    fig, ax = stacked_figure()
    if target_xy is not None:
        txy = np.asarray(target_xy, dtype=float)
        ax.plot(txy[:, 0], txy[:, 1], color="0.6", lw=4.0, alpha=0.6, label="target")
    elif "x_ref" in closed:
        ax.plot(closed["x_ref"], closed["y_ref"], color="0.6", lw=4.0, alpha=0.6, label="target")
    if open_loop is not None:
        o = columns_of(open_loop, ("x", "y"), "tracking_path_figure")
        ax.plot(o["x"], o["y"], color="C3", lw=1.0, ls="--", label="open loop (the plan's voltages)")
    ax.plot(c["x"], c["y"], color="C0", lw=1.4, label=f"closed loop ({controller})" if controller else "closed loop")
    ax.plot(c["x"][0], c["y"][0], "o", color="C2", ms=11, mfc="none", mew=2.0, label="start", zorder=5)
    finish_plane(ax, "Path of A: closed and open loop against the target")
    return fig


def tracking_error_figure(closed: Mapping[str, Any], open_loop: Mapping[str, Any] | None = None,
                          controller: str = "") -> Figure:
    """The tracking error |(x, y) - (x_ref, y_ref)| [m] against t, closed and open loop
    (log scale: they differ by orders of magnitude).

    Parameters
    ----------
    closed, open_loop : Mapping[str, array_like]
        ``t`` [s], ``x, y, x_ref, y_ref`` [m], (n,).
    controller : str, optional
        The controller's name, for the legend.

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = columns_of(closed, ("t", "x", "y", "x_ref", "y_ref"), "tracking_error_figure")
    fig, ax = stacked_figure()
    e = np.hypot(c["x"] - c["x_ref"], c["y"] - c["y_ref"])
    if open_loop is not None:
        o = columns_of(open_loop, ("t", "x", "y", "x_ref", "y_ref"), "tracking_error_figure")
        eo = np.hypot(o["x"] - o["x_ref"], o["y"] - o["y_ref"])
        ax.semilogy(o["t"], _log_floor(eo), color="C3", lw=1.0, ls="--", label="open loop")
    ax.semilogy(c["t"], _log_floor(e), color="C0", lw=1.2, label=f"closed loop ({controller})" if controller else "closed loop")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tracking error [m]")
    ax.set_title("Distance of A from the target")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return fig


def control_voltages_figure(closed: Mapping[str, Any], open_loop: Mapping[str, Any] | None = None,
                            bound: float | None = None) -> Figure:
    """The motor voltages of the closed loop against the plan's (the open loop's) [V].

    Parameters
    ----------
    closed, open_loop : Mapping[str, array_like]
        ``t`` [s], ``U1, U2`` [V] in force at each row, (n,).
    bound : float, optional
        The voltage bound [V], drawn dotted.

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = columns_of(closed, ("t", "U1", "U2"), "control_voltages_figure")
    fig, axes = stacked_figure(2)
    for k, ax in enumerate(axes, start=1):
        if open_loop is not None:
            o = columns_of(open_loop, ("t", f"U{k}"), "control_voltages_figure")
            ax.plot(o["t"], o[f"U{k}"], color="0.45", lw=1.0, ls="--", label=f"U{k}, plan")
        ax.plot(c["t"], c[f"U{k}"], color=f"C{k - 1}", lw=1.0, label=f"U{k}, closed loop ({WHEEL_LABELS[k - 1]})")
        if bound is not None:
            for b in (bound, -bound):
                ax.axhline(b, color="0.4", ls=":", lw=1.0)
        ax.set_ylabel("voltage [V]")
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best", fontsize="small")
    axes[0].set_title("Motor voltages: closed loop and plan")
    axes[-1].set_xlabel("t [s]")
    return fig


def solve_times_figure(control: Mapping[str, Any], period: float) -> Figure:
    """The controller's time per period [ms] against t, with the period (the deadline), and
    their distribution; failed solves marked.

    Parameters
    ----------
    control : Mapping[str, array_like]
        The columns of ``control.csv``: ``t`` [s], ``solve_time_s`` [s] (n,), and
        optionally ``success`` (n,) bool.
    period : float
        The control period [s].

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = columns_of(control, ("t", "solve_time_s"), "solve_times_figure")
    ms = 1e3 * c["solve_time_s"]
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    ax, hx = fig.subplots(1, 2, width_ratios=(3, 1), sharey=True)
    ax.plot(c["t"], ms, ".", ms=2.5, color="C0", label="per period")
    if "success" in control:
        bad = ~np.asarray(control["success"], dtype=bool)
        if bad.any():
            ax.plot(c["t"][bad], ms[bad], "x", color="C3", ms=5, label="failed solve")
    ax.axhline(1e3 * period, color="C3", ls="--", lw=1.0, label=f"period {1e3 * period:.4g} ms")
    if ms.size:
        p95 = float(np.percentile(ms, 95))
        ax.axhline(p95, color="C1", ls=":", lw=1.0, label=f"p95 {p95:.3g} ms")
        hx.hist(ms, bins=min(max(int(np.sqrt(ms.size)), 5), 60), orientation="horizontal", color="C0", alpha=0.8)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("controller time per period [ms]")
    ax.set_title("Solve times")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="x-small")
    hx.set_xlabel("periods")
    hx.grid(True, alpha=0.3)
    return fig


def plot_tracking(
    closed: Mapping[str, Any],
    open_loop: Mapping[str, Any] | None,
    control: Mapping[str, Any],
    outdir: str | os.PathLike[str],
    *,
    target_xy: np.ndarray | None = None,
    period: float = 0.05,
    controller: str = "",
    voltage_bound: float | None = None,
) -> list[Path]:
    """Write the figures of a track run into ``outdir``: ``tracking_path.png``,
    ``tracking_error.png``, ``control_voltages.png`` and, with rows in ``control``,
    ``solve_times.png``, atomically.

    Parameters
    ----------
    closed, open_loop, target_xy, controller
        As for :func:`tracking_path_figure`.
    control, period
        As for :func:`solve_times_figure`.
    outdir : str or os.PathLike
        Output directory.
    voltage_bound : float, optional
        The voltage bound [V] (:func:`control_voltages_figure`).

    Returns
    -------
    list[pathlib.Path]
        The files written, in that order.
    """
    out = Path(outdir)
    paths = [
        save_figure(tracking_path_figure(closed, open_loop, target_xy, controller), out / "tracking_path.png", dpi=DPI),
        save_figure(tracking_error_figure(closed, open_loop, controller), out / "tracking_error.png", dpi=DPI),
        save_figure(control_voltages_figure(closed, open_loop, voltage_bound), out / "control_voltages.png", dpi=DPI),
    ]
    if len(np.asarray(control.get("t", []))):
        paths.append(save_figure(solve_times_figure(control, period), out / "solve_times.png", dpi=DPI))
    return paths


def track_ensemble_figure(errors: Mapping[str, Any], title: str = "", controller: str = "") -> Figure:
    """The distributions of the runs' rms and max tracking errors [m], closed against open
    loop (histograms on a log axis).

    Parameters
    ----------
    errors : mapping
        ``rms_m``, ``max_m``, ``open_loop_rms_m``, ``open_loop_max_m``: (runs,) [m].
    title : str, optional
        The problem's name, for the title.
    controller : str, optional
        The controller's name, for the legend.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    axes = fig.subplots(2, 1)
    for ax, (what, label) in zip(axes, (("rms", "rms tracking error [m]"), ("max", "max tracking error [m]"))):
        sets = [(f"{what}_m", f"closed loop ({controller})" if controller else "closed loop", "C0"),
                (f"open_loop_{what}_m", "open loop", "C3")]
        vals = [np.asarray(errors.get(k, []), dtype=float) for k, _, _ in sets]
        vals = [v[np.isfinite(v) & (v > 0)] for v in vals]
        allv = np.concatenate([v for v in vals if v.size]) if any(v.size for v in vals) else np.array([1e-3])
        lo, hi = float(allv.min()), float(allv.max())
        bins = np.geomspace(lo / 1.2, hi * 1.2, 40) if hi > lo else 10
        for v, (_, name, color) in zip(vals, sets):
            if v.size:
                ax.hist(v, bins=bins, color=color, alpha=0.7,
                        label=f"{name}: median {np.median(v):.3g} m, p95 {np.percentile(v, 95):.3g} m")
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best", fontsize="x-small")
    head = f"{title}: " if title else ""
    n = max((np.asarray(errors.get("rms_m", [])).size), 0)
    fig.suptitle(f"{head}tracking errors of {n} realisations", fontsize="medium")
    return fig


def plot_track_ensemble(errors: Mapping[str, Any], path: str | os.PathLike[str], title: str = "",
                        controller: str = "") -> Path:
    """Write :func:`track_ensemble_figure` to ``path`` (format from its extension),
    atomically.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(track_ensemble_figure(errors, title, controller), path, dpi=DPI)
