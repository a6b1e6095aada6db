"""The ensemble's statistics over its runs: the common time grid of the bands, their mean
and percentiles, the distributions of per-run values, and the level below which a reaction
is rounding. Taken over the runs in index order, so that the numbers do not depend on where
or in which order the runs finished."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..problem.robot import Robot
from .realisation import BAND_QUANTITIES, RunOutcome

PERCENTILES = (5, 25, 50, 75, 95)
"""Percentiles of the bands and of the peak distributions [%]."""
BAND_POINTS = 501
"""Most instants on the common time grid of the bands."""
ROUNDING = 1e-9
"""A force smaller than ROUNDING times the robot's weight (a moment smaller than ROUNDING
times weight x half track) is rounding, not a signal (:func:`rounding_levels`). The
multipliers of the step QP carry errors of about 1e-16 of the forces in it (a lateral force
of 2.5e-14 N on a straight run of the shipped robot, which weighs 618 N); anything physical
is far above 6e-7 N."""


def band_times(duration: float, dt: float, points: int = BAND_POINTS) -> np.ndarray:
    """The common time grid of the bands [s]: every ``stride``-th output step, with
    ``stride`` the smallest that gives at most ``points`` instants, and the last step."""
    nsteps = max(int(round(duration / dt)), 1)
    stride = max(int(math.ceil(nsteps / max(points - 1, 1))), 1)
    k = np.arange(0, nsteps + 1, stride)
    if k[-1] != nsteps:
        k = np.append(k, nsteps)
    return k * dt


def rounding_levels(robot: Robot) -> dict[str, float]:
    """The level below which a reaction is rounding (:data:`ROUNDING` times the weight
    (m1 + 2 mk) g [N], and times the half track l for a moment [N m]), per quantity."""
    force = ROUNDING * float(sum(robot.static_loads()))
    levels = {q: force for q in ("F_lat", "R12", "N1", "N2", "F_susp")}
    levels["M12"] = force * robot.wheels.half_track
    return levels


def band_columns(t: np.ndarray, runs: Sequence[RunOutcome]) -> dict[str, np.ndarray]:
    """``t`` and, for each band quantity q, ``q_mean`` and ``q_p5 ... q_p95`` over ``runs``
    (in their order; NaN without any)."""
    out: dict[str, np.ndarray] = {"t": t}
    for q in BAND_QUANTITIES:
        if runs:
            Y = np.stack([r.bands[q] for r in runs])  # (runs, m)
            out[f"{q}_mean"] = Y.mean(axis=0)
            pct = np.percentile(Y, PERCENTILES, axis=0)
        else:
            out[f"{q}_mean"] = np.full(len(t), math.nan)
            pct = np.full((len(PERCENTILES), len(t)), math.nan)
        for p, row in zip(PERCENTILES, pct):
            out[f"{q}_p{p}"] = row
    return out


def distribution(values: np.ndarray) -> dict[str, float | int]:
    """n, mean, std (ddof 1), standard error of the mean, min, max and the
    :data:`PERCENTILES` of the finite values."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = len(v)
    out: dict[str, float | int] = {"n": n}
    nan = math.nan
    out["mean"] = float(v.mean()) if n else nan
    out["std"] = float(v.std(ddof=1)) if n > 1 else nan
    out["sem"] = out["std"] / math.sqrt(n) if n > 1 else nan
    out["min"] = float(v.min()) if n else nan
    out["max"] = float(v.max()) if n else nan
    for p in PERCENTILES:
        out[f"p{p}"] = float(np.percentile(v, p)) if n else nan
    return out
