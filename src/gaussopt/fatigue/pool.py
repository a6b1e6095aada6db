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

from .loads import RunCounts, RunDels, SpectraResult
from .spectra import Binned, ReactionSpectrum
from .student import t_quantile

CONFIDENCE = 0.95
"""Level of the confidence interval of the mean DEL (Student's t over the runs)."""
PERCENTILES = (5, 50, 95)


def del_distribution(values: Sequence[float]) -> dict[str, float | int]:
    """n, mean, p5, p50, p95 of the finite values, and the :data:`CONFIDENCE` interval of
    their mean, mean -+ t s / sqrt(n) (``ci_low``, ``ci_high``; NaN with fewer than two;
    t: :func:`gaussopt.fatigue.student.t_quantile`)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    out: dict[str, float | int] = {"n": n, "mean": float(v.mean()) if n else math.nan}
    for p in PERCENTILES:
        out[f"p{p}"] = float(np.percentile(v, p)) if n else math.nan
    if n > 1:
        half = t_quantile(0.5 + CONFIDENCE / 2, n - 1) * float(v.std(ddof=1)) / math.sqrt(n)
        out["ci_low"], out["ci_high"] = out["mean"] - half, out["mean"] + half
    else:
        out["ci_low"] = out["ci_high"] = math.nan
    return out


def run_columns(result: SpectraResult | RunCounts | RunDels) -> dict[str, float]:
    """A run's DELs as ``runs.csv`` columns: ``del_REACTION_mM`` (``del_F_susp_m3``)."""
    if isinstance(result, RunDels):
        return result.run_columns()
    return {f"del_{r}_m{m}": v for r in result.reactions for m, v in result.del_[r].items()}


POOL_BATCH = 256
"""Runs whose binned cycles are held before they are pooled in one go (bounded memory,
few array operations per run)."""


class PooledSpectra:
    """The spectra of an ensemble: :meth:`add` each run's :class:`SpectraResult` or
    :class:`RunCounts` in run order (or :meth:`offer` them as they arrive, in any order),
    then :meth:`result` (the pooled spectra) and :meth:`distribution` (of the runs' DELs).

    The damage sums, cycle counts and references are added run by run in run order; the
    binned cycles of :data:`POOL_BATCH` runs at a time
    (:meth:`gaussopt.fatigue.spectra.RangeMeanHistogram.merge_binned`, the same cells as
    merging each run in turn). Memory holds at most that many runs' bins, and the runs'
    DELs."""

    def __init__(self) -> None:
        self.pooled: SpectraResult | None = None
        self.runs = 0
        self.dels: dict[str, dict[str, list[float]]] = {}
        self._batch: dict[str, list[Binned]] = {}
        self._held = 0
        self._waiting: dict[int, RunCounts | SpectraResult | None] = {}
        self._next = 0
        self._names: tuple[str, ...] = ()

    def offer(self, index: int, run: RunCounts | SpectraResult | None) -> None:
        """Take the spectra of run ``index`` (0, 1, ...; None for a run that has none or
        failed) as the runs arrive, in any order: each is added once the runs before it
        have come; :meth:`result` adds the ones still waiting, in index order."""
        self._waiting[index] = run
        while self._next in self._waiting:
            run = self._waiting.pop(self._next)
            self._next += 1
            if run is not None:
                self.add(run)

    def add(self, run: RunCounts | SpectraResult) -> None:
        counts = run.counts() if isinstance(run, SpectraResult) else run
        if counts.binned is None or counts.damage is None:
            raise ValueError("pooling spectra: expected a run's counts, got one pooled already")
        self.runs += 1
        for r in counts.reactions:
            for m, v in counts.del_[r].items():
                self.dels.setdefault(r, {}).setdefault(m, []).append(v)
        if self.pooled is None:
            spec = counts.spec
            spectra = {r: ReactionSpectrum(r, spec.wohler_exponents, spec.bins) for r in counts.reactions}
            none = (np.zeros(0), np.zeros(0))
            psd = {r: tuple(a.copy() for a in counts.psd.get(r, none)) for r in counts.reactions}
            self.pooled = SpectraResult(spec, counts.reactions, spectra, psd, counts.rows, counts.t_first,
                                        counts.t_last, counts.reference_cycles, counts.distance)
            self._batch = {r: [] for r in counts.reactions}
        else:
            self._pool_scalars(counts)
        pool = self.pooled
        for r in counts.reactions:
            s = pool.spectra[r]
            for d, sums in zip(s.damage, counts.damage[r]):
                d.add_sums(sums)
            s.cycles += counts.cycles[r]
            s.samples += counts.samples[r]
            self._batch[r].append(counts.binned[r])
        self._held += 1
        if self._held >= POOL_BATCH:
            self._flush()

    def _pool_scalars(self, counts: RunCounts) -> None:
        pool = self.pooled
        if counts.reactions != pool.reactions:
            raise ValueError(f"pooling spectra: expected the reactions {pool.reactions}, got {counts.reactions}")
        for r in counts.reactions:
            if r not in counts.psd:  # (an ensemble's runs have none)
                continue
            f, p = pool.psd[r]
            q = counts.psd[r]
            if q[1].shape == p.shape:  # the mean of the runs' PSDs (one grid)
                pool.psd[r] = (f, p + (q[1] - p) / self.runs)
        pool.distance = None if pool.distance is None or counts.distance is None else pool.distance + counts.distance
        pool.rows += counts.rows
        pool.reference_cycles += counts.reference_cycles

    def _flush(self) -> None:
        for r, parts in self._batch.items():
            if parts:
                self.pooled.spectra[r].histogram.merge_binned(parts)
                parts.clear()
        self._held = 0

    def kept(self, run: RunCounts | SpectraResult) -> RunDels:
        """What to keep of a run once it is offered: its DELs as :class:`RunDels`, the
        column names shared with the runs before."""
        cols = run_columns(run)
        names = tuple(cols)
        if names != self._names:
            self._names = names
        return RunDels(self._names, np.fromiter(cols.values(), dtype=float, count=len(cols)))

    def drain(self) -> None:
        """Add the runs :meth:`offer` still holds (those after a run that never came), in
        index order."""
        for k in sorted(self._waiting):
            run = self._waiting.pop(k)
            if run is not None:
                self.add(run)

    def result(self) -> SpectraResult:
        """The pooled spectra (its ``del_``: the pooled DELs)."""
        self.drain()
        if self.pooled is None:
            raise ValueError("pooling spectra: no run added")
        self._flush()
        p = self.pooled
        p.del_ = {r: p.spectra[r].equivalent_loads(p.reference_cycles) for r in p.reactions}
        return p

    def distribution(self) -> dict[str, dict[str, dict[str, float | int]]]:
        """REACTION -> M -> :func:`del_distribution` of the runs' DELs."""
        return {r: {m: del_distribution(v) for m, v in by_m.items()} for r, by_m in self.dels.items()}
