"""The ensemble's statistics over its runs: the common time grid of the bands, their mean
and percentiles, the distributions of per-run values, and the level below which a reaction
is rounding (:mod:`gaussopt.output.rounding`). Taken over the runs in index order, so that the numbers do not depend on where
or in which order the runs finished."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..output.rounding import ROUNDING, rounding_levels
from .realisation import BAND_QUANTITIES, RunOutcome

PERCENTILES = (5, 25, 50, 75, 95)
"""Percentiles of the bands and of the peak distributions [%]."""
BAND_POINTS = 501
"""Most instants on the common time grid of the bands."""
__all__ = ["BAND_POINTS", "PERCENTILES", "ROUNDING", "band_columns", "band_times", "distribution", "rounding_levels"]

def band_times(duration: float, dt: float, points: int = BAND_POINTS) -> np.ndarray:
    """The common time grid of the bands [s]: every ``stride``-th output step, with
    ``stride`` the smallest that gives at most ``points`` instants, and the last step."""
    nsteps = max(int(round(duration / dt)), 1)
    stride = max(int(math.ceil(nsteps / max(points - 1, 1))), 1)
    k = np.arange(0, nsteps + 1, stride)
    if k[-1] != nsteps:
        k = np.append(k, nsteps)
    return k * dt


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
