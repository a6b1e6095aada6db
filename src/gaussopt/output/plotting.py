"""Figures of a run: the path in the plane, the speeds, the motor currents and voltages,
the constraint reactions and Gauss's measure of constraint Z (eq. 18).

This is the only gaussopt module that imports matplotlib. Figures are built with
:class:`matplotlib.figure.Figure` directly, never through ``pyplot``, so nothing here
needs a display or touches pyplot's global state: it runs headless whatever the backend.

Every function takes the run's columns, a mapping with (some of) the keys
``t, x, y, psi, V, Omega, phi1, phi2, i1, i2, U1, U2``, each a 1-D array of shape
``(nt,)`` in SI units and radians (the columns of ``trajectory.csv``):

* ``t`` [s]; ``x, y`` [m]: world position of A, the midpoint of the driving axle;
  ``psi`` [rad]: heading, counter-clockwise from the world x axis;
* ``V`` [m/s], ``Omega`` [rad/s]: the pseudo-velocities of eq. 4;
* ``i1, i2`` [A]: armature currents; ``U1, U2`` [V]: motor voltages, each held from its
  sample's time until the next one.

The reaction figures take the columns of ``reactions.csv`` as well (names, units and sign
conventions in :mod:`gaussopt.reactions`).

Wheel 1 is the right-hand wheel (at y1 = -l, spin rate (V + l Omega)/r), wheel 2 the
left-hand one.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from .files import save_figure

__all__ = [
    "FIGSIZE",
    "DPI",
    "electrical_figure",
    "figure_jobs",
    "gauss_figure",
    "draw_indices",
    "heading_mark_indices",
    "path_figure",
    "plot_electrical",
    "plot_gauss",
    "plot_path",
    "plot_reactions",
    "plot_run",
    "run_figures",
    "plot_speeds",
    "reactions_figure",
    "speeds_figure",
    "stuck_intervals",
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


def _columns(columns: Mapping[str, Any], keys: Sequence[str], what: str) -> dict[str, np.ndarray]:
    """The named columns as 1-D float arrays of one common, non-zero length."""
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


def _figure(nrows: int = 1) -> tuple[Figure, Any]:
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=True)
    return fig, axes


RUN_MARGINS = {"left": 0.125, "right": 0.975, "bottom": 0.095, "top": 0.935, "hspace": 0.08}
"""Fixed margins of the figures ``simulate`` draws (fractions of the 704 x 528 figure):
room for the tick labels and axis labels at this size and font. Matplotlib's constrained
layout measured every text on a first draw and took about 40 % of a figure's time."""


def _run_figure(nrows: int = 1) -> tuple[Figure, Any]:
    """A figure of :func:`plot_run`: stacked axes sharing x, with :data:`RUN_MARGINS`."""
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    fig.subplots_adjust(**RUN_MARGINS)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=True)
    return fig, axes


DRAW_BUCKETS = 1000
"""Buckets of :func:`draw_indices`: a figure 704 pixels wide has about 560 pixel columns of
axes, so keeping the extremes of 1000 buckets draws what all the samples draw."""


def _finish_plane(ax: Any, title: str) -> None:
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


def _triangles(x: np.ndarray, y: np.ndarray, psi: np.ndarray, size: float) -> np.ndarray:
    """Isosceles triangles pointing along the heading, centred on (x, y): shape (k, 3, 2)."""
    # In the platform frame (x1 forward, y1 left): apex ahead, base behind.
    local = size * np.array([[0.6, 0.0], [-0.4, 0.35], [-0.4, -0.35]])
    c, s = np.cos(psi), np.sin(psi)
    wx = x[:, None] + c[:, None] * local[None, :, 0] - s[:, None] * local[None, :, 1]
    wy = y[:, None] + s[:, None] * local[None, :, 0] + c[:, None] * local[None, :, 1]
    return np.stack([wx, wy], axis=-1)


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
        One axes, equal aspect, x [m] and y [m]. About :data:`HEADING_MARKS` triangles
        pointing along the heading psi mark the platform's orientation along the way.
    """
    c = _columns(columns, ("x", "y", "psi"), "plot_path")
    x, y, psi = c["x"], c["y"], c["psi"]
    fig, ax = _run_figure()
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
            _triangles(x[ok], y[ok], psi[ok], size),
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

    _finish_plane(ax, "Path of the axle midpoint A")
    return fig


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
    c = _columns(columns, ("t", "V", "Omega"), "plot_speeds")
    fig, (ax_v, ax_w) = _run_figure(2)
    t = c["t"]
    dv, dw = draw_indices(t.size, c["V"]), draw_indices(t.size, c["Omega"])
    ax_v.plot(t[dv], c["V"][dv], color="C0", label="V (speed of A)")
    ax_v.set_ylabel("V [m/s]")
    ax_v.set_title("Speed and yaw rate")
    ax_w.plot(t[dw], c["Omega"][dw], color="C1", label="Omega (yaw rate)")
    ax_w.set_ylabel("Omega [rad/s]")
    ax_w.set_xlabel("t [s]")
    for ax in (ax_v, ax_w):
        ax.grid(True, alpha=0.4)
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
    c = _columns(columns, ("t", "i1", "i2", "U1", "U2"), "plot_electrical")
    fig, (ax_i, ax_u) = _run_figure(2)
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
    """Write the three figures of a run into ``outdir`` (created if missing).

    Parameters
    ----------
    columns : Mapping[str, array_like]
        The run's columns (see the module docstring), each of shape ``(nt,)``.
    outdir : str or os.PathLike
        Output directory.

    Returns
    -------
    list[pathlib.Path]
        ``[outdir/path.png, outdir/speeds.png, outdir/electrical.png]``.
    """
    return [write() for _, write in figure_jobs("run", columns=columns, outdir=outdir)]


def run_figures(columns: Mapping[str, Any], outdir: str | os.PathLike[str]) -> list[tuple[Path, Any]]:
    """The figures :func:`plot_run` writes for these columns: (file, function) pairs, each
    function called as ``function(columns, file)``, in order (the road figure with a
    ``z`` column, the slip figure with ``v_slip_lat``)."""
    out = Path(outdir)
    jobs: list[tuple[Path, Any]] = [(out / "path.png", plot_path), (out / "speeds.png", plot_speeds),
                                    (out / "electrical.png", plot_electrical)]
    if "z" in columns:
        jobs.append((out / "road.png", plot_road))
    if "v_slip_lat" in columns:
        jobs.append((out / "slip.png", plot_slip))
    return jobs


def figure_jobs(kind: str, **inputs: Any) -> list[tuple[Path, Callable[[], Path]]]:
    """The figures of :func:`plot_run` (``kind="run"``: ``columns, outdir``), of
    :func:`plot_optimization` (``kind="optimization"``: its arguments by name) or of
    :func:`plot_ensemble` (``kind="ensemble"``: its arguments by name) as jobs:
    (file, a call without arguments that writes it and returns its path), in the order
    those functions return them. :mod:`gaussopt.output.figure_process` shares them between
    two processes."""
    if kind == "run":
        cols = inputs["columns"]
        return [(path, functools.partial(draw, cols, path)) for path, draw in run_figures(cols, inputs["outdir"])]
    if kind == "optimization":
        return _optimization_jobs(**inputs)
    if kind == "ensemble":
        return _ensemble_jobs(**inputs)
    raise ValueError(f"figure_jobs: unknown kind {kind!r} (expected run, optimization or ensemble)")


def warm_up() -> None:
    """Draw one small figure with a title, ticks and a legend to memory: the first figure
    of a process loads the fonts and sets up the Agg canvas, which then costs nothing to the
    figures that follow (:mod:`gaussopt.output.figure_process` does this while a run steps)."""
    import io

    fig = Figure(figsize=(2.0, 1.5), dpi=40)
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, 1.0], label="warm-up")
    ax.set_title("warm-up")
    ax.set_xlabel("t [s]")
    ax.legend(loc="upper left", fontsize="small")
    fig.savefig(io.BytesIO(), format="png")


def road_figure(columns: Mapping[str, Any]) -> Figure:
    """The road under the robot and the body's response (the seed's Fig. 4a): h(s) over
    the distance travelled, and z(t) with h(t) against time (eq. 17)."""
    c = _columns(columns, ("t", "s", "h", "z"), "road figure")
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    fig.subplots_adjust(**{**RUN_MARGINS, "hspace": 0.45})
    ax1, ax2 = fig.subplots(2, 1)  # different x axes: distance, then time
    order = np.argsort(c["s"], kind="stable")
    s_sorted, h_sorted = c["s"][order], c["h"][order]
    dh = draw_indices(s_sorted.size, h_sorted)
    ax1.plot(s_sorted[dh], 1e3 * h_sorted[dh], color="0.35", lw=1.2, label="road height h(s)")
    ax1.set_xlabel("distance travelled s [m]")
    ax1.set_ylabel("h [mm]")
    ax1.set_title("Road profile under the robot")
    ax1.grid(True, alpha=0.4)
    t = c["t"]
    dh, dz = draw_indices(t.size, c["h"]), draw_indices(t.size, c["z"])
    ax2.plot(t[dh], 1e3 * c["h"][dh], color="0.6", lw=1.0, label="h(t) under the robot")
    ax2.plot(t[dz], 1e3 * c["z"][dz], color="C0", lw=1.4, label="body z(t) (eq. 17)")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("[mm]")
    ax2.set_title("Vertical motion of the body")
    ax2.grid(True, alpha=0.4)
    ax2.legend(loc="upper right", fontsize=8)
    return fig


def plot_road(columns: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write :func:`road_figure` to ``path``."""
    return save_figure(road_figure(columns), path)


def slip_figure(columns: Mapping[str, Any]) -> Figure:
    """Slip velocities of the contacts (wheel slip): longitudinal per wheel and lateral."""
    c = _columns(columns, ("t", "v_slip1", "v_slip2", "v_slip_lat"), "slip figure")
    fig, ax = _run_figure(1)
    t = c["t"]
    for key, kw in (("v_slip1", dict(color="C0", label=f"longitudinal ({WHEEL_LABELS[0]})")),
                    ("v_slip2", dict(color="C1", ls="--", label=f"longitudinal ({WHEEL_LABELS[1]})")),
                    ("v_slip_lat", dict(color="C3", lw=1.6, label="lateral (axle, + left)"))):
        d = draw_indices(t.size, c[key])
        ax.plot(t[d], c[key][d], **kw)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("slip velocity [m/s]")
    ax.set_title("Wheel slip: contact-point velocities")
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=8)
    return fig


def plot_slip(columns: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write :func:`slip_figure` to ``path``."""
    return save_figure(slip_figure(columns), path)


# ---- reactions and Gauss's measure of constraint (reactions.csv) --------------------

REACTIONS_FIGSIZE = (8.0, 11.0)
"""Size of the reactions figure [in]: five stacked panels, legends to the right."""
GAUSS_FIGSIZE = (8.0, 5.6)
"""Size of the Gauss Z figure [in]."""
MIN_SPAN_FRACTION = 0.004
"""Stuck intervals shorter than this fraction of the time span are drawn this wide, so
that a stick of a few steps stays visible."""
EPS = float(np.finfo(float).eps)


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


def _legend_right(ax) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0.0)


def reactions_figure(traj_columns: Mapping[str, Any], reac_columns: Mapping[str, Any]) -> Figure:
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

    Returns
    -------
    matplotlib.figure.Figure
    """
    tr = _columns(traj_columns, ("t", "stuck1", "stuck2"), "plot_reactions")
    keys = ("t", "F_trac1", "F_trac2", "F_lat", "F_lat1", "F_lat2",
            "R12_x", "R12_y", "M12", "M_fr1", "M_fr2")
    c = _columns(reac_columns, keys, "plot_reactions")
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

    ax_lat.plot(t, c["F_lat"], color="0.55", lw=3.2, label="F_lat (total)")
    for k, style in ((1, "-"), (2, "--")):
        ax_lat.plot(t, c[f"F_lat{k}"], color=f"C{k - 1}", ls=style, lw=1.0,
                    label=f"F_lat{k} ({WHEEL_LABELS[k - 1]})")
    ax_lat.set_ylabel("lateral [N]")
    ax_lat.set_title("Ground on the axle, across the heading (+ left)", fontsize="medium")

    ax_r.plot(t, np.hypot(c["R12_x"], c["R12_y"]), color="0.55", lw=3.2, label="|R12|")
    ax_r.plot(t, c["R12_x"], color="C0", label="R12_x (forward)")
    ax_r.plot(t, c["R12_y"], color="C1", ls="--", label="R12_y (left)")
    ax_r.set_ylabel("force [N]")
    ax_r.set_title("Wheels on the platform at A (eq. 19), platform frame", fontsize="medium")

    ax_m.plot(t, c["M12"], color="C2", label="M12 (about A, ccw +)")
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
    c = _columns(reac_columns, ("t", "Z", "Z_eq18"), "plot_gauss")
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
    traj_columns: Mapping[str, Any], reac_columns: Mapping[str, Any], path: str | os.PathLike[str]
) -> Path:
    """Write :func:`reactions_figure` to ``path`` (format from its extension), atomically.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(reactions_figure(traj_columns, reac_columns), path, dpi=DPI)


def plot_gauss(reac_columns: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write :func:`gauss_figure` to ``path`` (format from its extension), atomically.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(gauss_figure(reac_columns), path, dpi=DPI)


# ---- voltage optimisation (gaussopt optimize) -----------------------------------------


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
    c = _columns(columns, ("x", "y", "psi"), "plot_optimization_path")
    fig, ax = _figure()
    if target_xy is not None:
        txy = np.asarray(target_xy, dtype=float)
        ax.plot(txy[:, 0], txy[:, 1], color="0.6", lw=4.0, alpha=0.6, label="target")
    elif "x_ref" in columns:
        ax.plot(columns["x_ref"], columns["y_ref"], color="0.6", lw=4.0, alpha=0.6, label="target")
    ax.plot(c["x"], c["y"], color="C0", lw=1.6, label="optimised (collocation)")
    if replay is not None:
        r = _columns(replay, ("x", "y"), "plot_optimization_path")
        ax.plot(r["x"], r["y"], color="C3", lw=1.0, ls="--", label="replay (simulator, dt = 1 ms)")
    x, y, psi = c["x"], c["y"], c["psi"]
    extent = float(max(np.ptp(x), np.ptp(y))) if x.size > 1 else 0.0
    idx = heading_mark_indices(x.size)
    ax.add_collection(PolyCollection(
        _triangles(x[idx], y[idx], psi[idx], 0.04 * extent if extent > 0 else 0.05),
        facecolors="C1", edgecolors="k", linewidths=0.5, alpha=0.8, label="heading", zorder=3,
    ))
    ax.plot(x[0], y[0], "o", color="C2", ms=11, mfc="none", mew=2.0, label="start", zorder=5)
    ax.plot(x[-1], y[-1], "s", color="C3", ms=6, label="end", zorder=4)
    _finish_plane(ax, "Optimised path of A against the target")
    return fig


def voltages_figure(
    knots: Mapping[str, Any], hold: str = "linear", bound: float | None = None
) -> Figure:
    """The optimised voltage knots U1, U2 against time.

    Parameters
    ----------
    knots : Mapping[str, array_like]
        ``t`` [s], ``U1, U2`` [V] (the rows of ``voltages.csv``), shape ``(m,)``.
    hold : ``linear`` (straight lines between the knots) or ``zero_order`` (steps).
    bound : float, optional
        The voltage bound [V], drawn as dotted lines.
    """
    c = _columns(knots, ("t", "U1", "U2"), "plot_voltages")
    fig, ax = _figure()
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
    """
    c = _columns(columns, ("t", "i1", "i2"), "plot_currents")
    fig, ax = _figure()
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
    t : (n,) [s]; F_lat : (n,) [N] (+ to the left); limit : [N]
    """
    fig, ax = _figure()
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
    """
    return [write() for _, write in _optimization_jobs(
        columns=columns, knots=knots, outdir=outdir, hold=hold, target_xy=target_xy, replay=replay,
        voltage_bound=voltage_bound, current_bound=current_bound, lateral=lateral)]


def _optimization_jobs(*, columns, knots, outdir, hold="linear", target_xy=None, replay=None,
                       voltage_bound=None, current_bound=None, lateral=None) -> list[tuple[Path, Callable[[], Path]]]:
    """:func:`plot_optimization`'s figures as jobs (see :func:`figure_jobs`)."""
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


# ---- ensembles (gaussopt simulate --runs) ---------------------------------------------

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


def _zero_to_rounding(ax, values: np.ndarray, level: float, label: str) -> None:
    """Say on an axis that its quantity is zero: all |values| below the rounding level."""
    top = float(np.nanmax(np.abs(values))) if np.isfinite(values).any() else 0.0
    ax.axhline(0.0, color="C0", lw=1.2)
    ax.set_ylim(-1.0, 1.0)
    ax.set_yticks([0.0])
    ax.text(0.5, 0.75, f"{label}: zero to rounding\n(|values| <= {top:.2g}, below the level {level:.2g})",
            transform=ax.transAxes, ha="center", va="center", fontsize="x-small")


def _ensemble_figure(nrows: int, ncols: int, **kw) -> tuple[Figure, np.ndarray]:
    """A grid of panels with fixed margins: the ensemble's figures are drawn at the end of
    a command whose whole time counts, and a layout engine costs a third of a figure."""
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    axes = fig.subplots(nrows, ncols, **kw)
    fig.subplots_adjust(left=0.11, right=0.98, bottom=0.1, top=0.9, wspace=0.42 if ncols == 2 else 0.25,
                        hspace=0.12 if kw.get("sharex") else 0.4)
    return fig, axes.ravel()


def _bands_figure(c: Mapping[str, np.ndarray], panels, suptitle: str, rounding: Mapping[str, float]) -> Figure:
    fig, axes = _ensemble_figure(2, 2, sharex=True)
    t = c["t"]
    for ax, (q, label) in zip(axes, panels):
        values = np.concatenate([c[f"{q}_{s}"] for s in ("mean", "p5", "p95")])
        level = rounding.get(q)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.4)
        if level is not None and np.isfinite(values).any() and np.nanmax(np.abs(values)) < level:
            _zero_to_rounding(ax, values, level, label)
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
    return ["t"] + [f"{q}_{s}" for q, _ in panels for s in ("mean", "p5", "p25", "p50", "p75", "p95")]


def _ensemble_title(title: str, what: str, runs: int | None) -> str:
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
    title, runs : the problem's name and the number of runs, for the title.
    rounding : quantity -> the level [its unit] below which it is rounding: a panel whose
        values all lie below it says that its quantity is zero instead of plotting the noise
        (F_lat on a straight run is about 1e-14 N).
    """
    c = _columns(band_columns, _band_keys(ENSEMBLE_BANDS), "ensemble_bands_figure")
    return _bands_figure(c, ENSEMBLE_BANDS, _ensemble_title(title, "ensemble bands", runs), rounding or {})


def ensemble_loads_figure(band_columns: Mapping[str, Any], title: str = "", runs: int | None = None,
                          rounding: Mapping[str, float] | None = None) -> Figure:
    """Percentile bands, as in :func:`ensemble_bands_figure`, of what the road changes: the
    normal loads N1, N2 [N] (eq. 16), the body's vertical displacement z [m] and the
    suspension force F_susp [N], + up (eq. 17)."""
    c = _columns(band_columns, _band_keys(ENSEMBLE_LOAD_BANDS), "ensemble_loads_figure")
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
    least : mapping, optional
        ``N1``, ``N2`` -> (runs,) least values.
    rounding : as for :func:`ensemble_bands_figure`: a quantity whose peaks all lie below
        it is said to be zero.
    window : what the peaks are taken over, for the title.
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
) -> list[Path]:
    """Write ``ensemble_bands.png`` (:func:`ensemble_bands_figure`), ``ensemble_loads.png``
    (:func:`ensemble_loads_figure`) and ``ensemble_peaks.png``
    (:func:`ensemble_peaks_figure`) into ``outdir``, atomically."""
    return [write() for _, write in _ensemble_jobs(band_columns=band_columns, peaks=peaks, outdir=outdir,
                                                   title=title, runs=runs, least=least, rounding=rounding,
                                                   window=window)]


def _ensemble_jobs(*, band_columns, peaks, outdir, title="", runs=None, least=None, rounding=None, window=""):
    """The figures of :func:`plot_ensemble` as jobs (see :func:`figure_jobs`)."""
    out = Path(outdir)

    def job(name, make):
        path = out / name
        return path, lambda: save_figure(make(), path, dpi=DPI)

    return [
        job("ensemble_bands.png", lambda: ensemble_bands_figure(band_columns, title, runs, rounding)),
        job("ensemble_loads.png", lambda: ensemble_loads_figure(band_columns, title, runs, rounding)),
        job("ensemble_peaks.png", lambda: ensemble_peaks_figure(peaks, title, least, rounding, window)),
    ]


# ---- identification from a measured log (gaussopt identify, issue 16) --------------------

IDENTIFY_LABELS = {
    "x": "x [m]", "y": "y [m]", "psi": "psi [rad]", "V": "V [m/s]", "Omega": "Omega [rad/s]",
    "phi1": "phi1 [rad]", "phi2": "phi2 [rad]", "phi1dot": "phi1' [rad/s]", "phi2dot": "phi2' [rad/s]",
    "i1": "i1 [A]", "i2": "i2 [A]",
}
"""Axis labels of the measured columns."""
IDENTIFY_PANEL_HEIGHT = 1.25
"""Height of one column's panel [in] (the figures grow with the number of columns)."""


def _identify_figure(n: int) -> tuple[Figure, list]:
    fig = Figure(figsize=(FIGSIZE[0], max(FIGSIZE[1], 0.8 + IDENTIFY_PANEL_HEIGHT * n)), dpi=DPI, layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def identify_fit_figure(columns: Mapping[str, Any], measured: Sequence[str]) -> Figure:
    """Measured against fitted, one panel per measured column.

    ``columns`` are those of an identify folder's ``trajectory.csv``: ``t`` (nt,) [s], the
    fitted columns and, for each measured column c, ``c_measured`` (NaN: no sample)."""
    keys = ["t", *measured, *(f"{c}_measured" for c in measured)]
    col = _columns(columns, keys, "identify_fit_figure")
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
    band of +-1 noise std that weights it."""
    keys = ["t", *measured, *(f"{c}_measured" for c in measured)]
    col = _columns(columns, keys, "identify_residuals_figure")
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
                  noise: Mapping[str, float], outdir: str | os.PathLike[str]) -> list[Path]:
    """Write the figures of an identification into ``outdir``: ``fit.png``
    (:func:`identify_fit_figure`), ``residuals.png`` (:func:`identify_residuals_figure`) and
    ``reactions.png`` (:func:`reactions_figure` along the fitted trajectory).

    Returns
    -------
    list[pathlib.Path]
    """
    out = Path(outdir)
    return [
        save_figure(identify_fit_figure(columns, measured), out / "fit.png", dpi=DPI),
        save_figure(identify_residuals_figure(columns, measured, noise), out / "residuals.png", dpi=DPI),
        plot_reactions(columns, reac_columns, out / "reactions.png"),
    ]


# ---- closed-loop tracking (gaussopt track) ---------------------------------------------------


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
    controller : str
        The controller's name, for the legend.
    """
    c = _columns(closed, ("x", "y"), "tracking_path_figure")
    fig, ax = _figure()
    if target_xy is not None:
        txy = np.asarray(target_xy, dtype=float)
        ax.plot(txy[:, 0], txy[:, 1], color="0.6", lw=4.0, alpha=0.6, label="target")
    elif "x_ref" in closed:
        ax.plot(closed["x_ref"], closed["y_ref"], color="0.6", lw=4.0, alpha=0.6, label="target")
    if open_loop is not None:
        o = _columns(open_loop, ("x", "y"), "tracking_path_figure")
        ax.plot(o["x"], o["y"], color="C3", lw=1.0, ls="--", label="open loop (the plan's voltages)")
    ax.plot(c["x"], c["y"], color="C0", lw=1.4, label=f"closed loop ({controller})" if controller else "closed loop")
    ax.plot(c["x"][0], c["y"][0], "o", color="C2", ms=11, mfc="none", mew=2.0, label="start", zorder=5)
    _finish_plane(ax, "Path of A: closed and open loop against the target")
    return fig


def tracking_error_figure(closed: Mapping[str, Any], open_loop: Mapping[str, Any] | None = None,
                          controller: str = "") -> Figure:
    """The tracking error |(x, y) - (x_ref, y_ref)| [m] against t, closed and open loop
    (log scale: they differ by orders of magnitude).

    Parameters
    ----------
    closed, open_loop : Mapping[str, array_like]
        ``t`` [s], ``x, y, x_ref, y_ref`` [m], (n,).
    """
    c = _columns(closed, ("t", "x", "y", "x_ref", "y_ref"), "tracking_error_figure")
    fig, ax = _figure()
    e = np.hypot(c["x"] - c["x_ref"], c["y"] - c["y_ref"])
    if open_loop is not None:
        o = _columns(open_loop, ("t", "x", "y", "x_ref", "y_ref"), "tracking_error_figure")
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
    """
    c = _columns(closed, ("t", "U1", "U2"), "control_voltages_figure")
    fig, axes = _figure(2)
    for k, ax in enumerate(axes, start=1):
        if open_loop is not None:
            o = _columns(open_loop, ("t", f"U{k}"), "control_voltages_figure")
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
    """
    c = _columns(control, ("t", "solve_time_s"), "solve_times_figure")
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
    ``tracking_error.png``, ``control_voltages.png`` and ``solve_times.png``.

    Returns
    -------
    list[pathlib.Path]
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
    """Write :func:`track_ensemble_figure` to ``path``, atomically."""
    return save_figure(track_ensemble_figure(errors, title, controller), path, dpi=DPI)
