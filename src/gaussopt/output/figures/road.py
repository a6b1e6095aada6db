"""The figure of a run on a road: the road's height under the robot and the body's
vertical response (eq. 17).

The columns are those of ``trajectory.csv``: ``t`` [s], ``s`` [m] (distance travelled),
``h`` [m] (road height under the robot) and ``z`` [m] (vertical displacement of the body),
each of shape ``(nt,)``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .common import DPI, FIGSIZE, RUN_MARGINS, columns_of, draw_indices, save_figure

__all__ = ["plot_road", "road_figure"]


def road_figure(columns: Mapping[str, Any]) -> Figure:
    """The road under the robot and the body's response (the seed's Fig. 4a): h(s) over
    the distance travelled, and z(t) with h(t) against time (eq. 17).

    Parameters
    ----------
    columns : Mapping[str, array_like]
        Needs ``t`` [s], ``s, h, z`` [m], each of shape ``(nt,)``.

    Returns
    -------
    matplotlib.figure.Figure
        Two axes: h [mm] against s [m], and h, z [mm] against t [s].
    """
    c = columns_of(columns, ("t", "s", "h", "z"), "road figure")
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
    """Write :func:`road_figure` to ``path`` (format from its extension), atomically.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(road_figure(columns), path)
