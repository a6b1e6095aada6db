"""Load spectra over an ensemble of runs: the pooled spectrum of all the runs' cycles and
the distribution of the runs' damage-equivalent loads.

Pooling adds each run's binned cycles (at the larger width, exactly: the widths are powers
of two) and its damage sums; the pooled DEL is (sum over runs of sum n_i S_i^M / sum over
runs of N_ref)^(1/M), the load that done once per reference of every run does the damage
of all of them. The runs are added in their order, so the pooled numbers depend on the
runs alone, not on which worker counted which.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats

from .loads import SpectraResult
from .spectra import ReactionSpectrum

CONFIDENCE = 0.95
"""Level of the confidence interval of the mean DEL (Student's t over the runs)."""
PERCENTILES = (5, 50, 95)


def del_distribution(values: Sequence[float]) -> dict[str, float | int]:
    """n, mean, p5, p50, p95 of the finite values, and the :data:`CONFIDENCE` interval of
    their mean, mean -+ t s / sqrt(n) (``ci_low``, ``ci_high``; NaN with fewer than two)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    out: dict[str, float | int] = {"n": n, "mean": float(v.mean()) if n else math.nan}
    for p in PERCENTILES:
        out[f"p{p}"] = float(np.percentile(v, p)) if n else math.nan
    if n > 1:
        half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1)) * float(v.std(ddof=1)) / math.sqrt(n)
        out["ci_low"], out["ci_high"] = out["mean"] - half, out["mean"] + half
    else:
        out["ci_low"] = out["ci_high"] = math.nan
    return out


def run_columns(result: SpectraResult) -> dict[str, float]:
    """A run's DELs as ``runs.csv`` columns: ``del_REACTION_mM`` (``del_F_susp_m3``)."""
    return {f"del_{r}_m{m}": v for r in result.reactions for m, v in result.del_[r].items()}


class PooledSpectra:
    """The spectra of an ensemble: :meth:`add` each run's :class:`SpectraResult` in run
    order, then :meth:`result` (the pooled spectra) and :meth:`distribution` (of the
    runs' DELs)."""

    def __init__(self) -> None:
        self.pooled: SpectraResult | None = None
        self.runs = 0
        self.dels: dict[str, dict[str, list[float]]] = {}

    def add(self, run: SpectraResult) -> None:
        self.runs += 1
        for r in run.reactions:
            for m, v in run.del_[r].items():
                self.dels.setdefault(r, {}).setdefault(m, []).append(v)
        if self.pooled is None:
            spectra = {}
            for r in run.reactions:
                s = ReactionSpectrum(r, run.spec.wohler_exponents, run.spec.bins)
                s.merge(run.spectra[r])
                spectra[r] = s
            psd = {r: (f, p.copy()) for r, (f, p) in run.psd.items()}
            self.pooled = SpectraResult(run.spec, run.reactions, spectra, psd, run.rows, run.t_first, run.t_last,
                                        run.reference_cycles, run.distance)
            return
        pool = self.pooled
        if run.reactions != pool.reactions:
            raise ValueError(f"pooling spectra: expected the reactions {pool.reactions}, got {run.reactions}")
        for r in run.reactions:
            pool.spectra[r].merge(run.spectra[r])
            f, p = pool.psd[r]
            if run.psd[r][1].shape == p.shape:  # the mean of the runs' PSDs (one grid)
                pool.psd[r] = (f, p + (run.psd[r][1] - p) / self.runs)
        pool.rows += run.rows
        pool.reference_cycles += run.reference_cycles
        pool.distance = None if pool.distance is None or run.distance is None else pool.distance + run.distance

    def result(self) -> SpectraResult:
        """The pooled spectra (its ``del_``: the pooled DELs)."""
        if self.pooled is None:
            raise ValueError("pooling spectra: no run added")
        p = self.pooled
        p.del_ = {r: p.spectra[r].equivalent_loads(p.reference_cycles) for r in p.reactions}
        return p

    def distribution(self) -> dict[str, dict[str, dict[str, float | int]]]:
        """REACTION -> M -> :func:`del_distribution` of the runs' DELs."""
        return {r: {m: del_distribution(v) for m, v in by_m.items()} for r, by_m in self.dels.items()}

