"""The residual bootstrap of a fit: standard deviations that do not lean on the
linearisation (``identify.bootstrap``).

Each resample keeps the fitted outputs and adds to them residuals drawn with replacement
from the fit's own residuals, column by column (the noise is taken as independent of the
row, not necessarily Gaussian); the fit is solved again from the optimum, and the spread
of the refitted parameters is their bootstrap standard deviation. It costs one warm-started
solve per resample.
"""

from __future__ import annotations

from typing import Any

import numpy as np

BOOTSTRAP_SEED = 0
"""Seed of the resampling."""


def residual_bootstrap(identifier, w: np.ndarray, par: np.ndarray, bounds: tuple[np.ndarray, np.ndarray],
                       count: int) -> dict[str, Any]:
    """The bootstrap of the fit ``w`` (a scaled decision vector of
    :class:`gaussopt.estimation.identifier.Identifier` ``identifier``, at the NLP
    parameters ``par``) with ``count`` resamples.

    Returns
    -------
    dict
        ``{resamples, converged, seed, std: {key: std [SI]}, mean: {key: mean [SI]}}``;
        ``std`` is NaN with fewer than two converged resamples.
    """
    idf = identifier
    nm = len(idf.spec.measured)
    r = np.array(idf.tr.residuals(w, par)).ravel().reshape(idf.N + 1, nm).T  # W (y - Y), (nm, N + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        fitted = np.where(idf.W > 0, idf.Y + r / np.where(idf.W > 0, idf.W, 1.0), 0.0)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    lbx, ubx = bounds
    thetas = []
    for k in range(count):
        idf.progress_line(f"bootstrap {k + 1} of {count}")
        Yb = idf.Y.copy()
        for a in range(nm):
            on = np.flatnonzero(idf.W[a] > 0)
            errors = idf.Y[a, on] - fitted[a, on]
            Yb[a, on] = fitted[a, on] + rng.choice(errors, on.size, replace=True)
        run = idf.solve_from(w, idf.nlp_parameters(Yb), lbx, ubx)
        if run["interrupted"]:
            break
        if run["success"]:
            thetas.append(idf.unpack(run["w"])[0])
    T = np.array(thetas).reshape(len(thetas), len(idf.keys))
    std = T.std(axis=0, ddof=1) if len(thetas) > 1 else np.full(len(idf.keys), np.nan)
    mean = T.mean(axis=0) if len(thetas) else np.full(len(idf.keys), np.nan)
    return {"resamples": count, "converged": len(thetas), "seed": BOOTSTRAP_SEED,
            "std": dict(zip(idf.keys, std.tolist())), "mean": dict(zip(idf.keys, mean.tolist()))}
