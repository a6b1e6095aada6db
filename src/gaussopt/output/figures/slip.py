"""The figure of a run with wheel slip: the velocities of the contact points.

The columns are those of ``trajectory.csv``: ``t`` [s] and ``v_slip1, v_slip2`` [m/s]
(longitudinal slip of wheel 1, the right-hand one, and wheel 2), ``v_slip_lat`` [m/s]
(lateral slip of the axle, + to the left), each of shape ``(nt,)``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from .common import WHEEL_LABELS, columns_of, draw_indices, margins_figure, save_figure

__all__ = ["plot_slip", "slip_figure"]


def slip_figure(columns: Mapping[str, Any]) -> Figure:
    """Slip velocities of the contacts (wheel slip): longitudinal per wheel and lateral.

    Parameters
    ----------
    columns : Mapping[str, array_like]
        Needs ``t`` [s] and ``v_slip1, v_slip2, v_slip_lat`` [m/s], each of shape ``(nt,)``.

    Returns
    -------
    matplotlib.figure.Figure
        One axes: the slip velocities [m/s] against t [s].
    """
    c = columns_of(columns, ("t", "v_slip1", "v_slip2", "v_slip_lat"), "slip figure")
    fig, ax = margins_figure(1)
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
    """Write :func:`slip_figure` to ``path`` (format from its extension), atomically.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(slip_figure(columns), path)
