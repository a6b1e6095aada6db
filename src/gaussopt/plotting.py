"""Figures of a run: the path in the plane, the speeds, the motor currents and voltages.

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

Wheel 1 is the right-hand wheel (at y1 = -l, spin rate (V + l Omega)/r), wheel 2 the
left-hand one.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from .io import save_figure

__all__ = [
    "FIGSIZE",
    "DPI",
    "electrical_figure",
    "heading_mark_indices",
    "path_figure",
    "plot_electrical",
    "plot_path",
    "plot_run",
    "plot_speeds",
    "speeds_figure",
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
    fig, ax = _figure()
    ax.plot(x, y, color="C0", lw=1.5, label="path of A")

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

    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Path of the axle midpoint A")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")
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
    fig, (ax_v, ax_w) = _figure(2)
    ax_v.plot(c["t"], c["V"], color="C0", label="V (speed of A)")
    ax_v.set_ylabel("V [m/s]")
    ax_v.set_title("Speed and yaw rate")
    ax_w.plot(c["t"], c["Omega"], color="C1", label="Omega (yaw rate)")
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
    fig, (ax_i, ax_u) = _figure(2)
    t = c["t"]
    for k, (color, style) in enumerate((("C0", "-"), ("C1", "--")), start=1):
        ax_i.plot(t, c[f"i{k}"], color=color, ls=style, label=f"i{k} ({WHEEL_LABELS[k - 1]})")
        ax_u.plot(
            t, c[f"U{k}"], color=color, ls=style, drawstyle="steps-post",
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
    out = Path(outdir)
    return [
        plot_path(columns, out / "path.png"),
        plot_speeds(columns, out / "speeds.png"),
        plot_electrical(columns, out / "electrical.png"),
    ]
