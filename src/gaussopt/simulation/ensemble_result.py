"""The outcome of an ensemble: its runs in index order, their statistics
(``ensemble.json``), its tables (``runs.csv``, ``ensemble.csv``) and its figures."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..output.json_file import write_json
from ..output.tables import write_columns, write_csv, write_text_table
from .realisation import FINAL_QUANTITIES, LEAST_QUANTITIES, PEAK_QUANTITIES, PEAK_UNITS, PeakWindow, RunOutcome
from .reduction import band_columns, distribution


@dataclass
class EnsembleResult:
    """The outcome of :func:`gaussopt.simulation.ensemble.run_ensemble`: the runs finished,
    in index order, and their statistics."""

    name: str
    source: str
    seed: int
    workers: int
    """Worker processes (on a Dask cluster: the workers it had at the start)."""
    scheduler: str | None
    t: np.ndarray
    """The common time grid (m,) [s]."""
    runs: list[RunOutcome]
    """The runs that finished (successfully or not), ordered by index."""
    wall_time_s: float = 0.0
    random: bool = True
    """False if the problem has no random disturbances (every run is the same)."""
    requested: int = 0
    """N, the runs asked for."""
    status: str = "completed"
    """``completed`` (every run finished), ``interrupted`` (a signal, or ``should_stop``),
    ``no_workers`` (the Dask cluster lost its workers), ``scheduler_lost`` (the client lost
    its Dask scheduler) or ``workers_failed`` (the worker
    processes of this machine kept dying)."""
    message: str = ""
    window: PeakWindow = PeakWindow()
    rounding: dict[str, float] = field(default_factory=dict)
    """Quantity -> the level below which it is rounding (:func:`gaussopt.simulation.reduction.rounding_levels`)."""
    steps_per_run: int = 0
    spectra_pool: Any = None
    """The successful runs' spectra pooled in index order as they arrived
    (:class:`gaussopt.fatigue.PooledSpectra`), or None: then :meth:`pooled_spectra` pools
    the runs' own."""

    @property
    def complete(self) -> bool:
        return self.status == "completed" and len(self.runs) == self.requested

    @property
    def succeeded(self) -> list[RunOutcome]:
        return [r for r in self.runs if r.success]

    @property
    def success(self) -> bool:
        return self.complete and all(r.success for r in self.runs)

    def runs_columns(self) -> dict[str, list]:
        """The rows of ``runs.csv`` as columns (``status`` is text): :func:`runs_columns`
        of the runs, and with spectra each run's DELs, ``del_REACTION_mM`` (NaN for a run
        without)."""
        cols = runs_columns(self.runs)
        names = self._del_columns()
        if names:
            dels = [r.spectra_dels for r in self.runs]  # once a run (not once a column)
            for name in names:
                cols[name] = [d.get(name, math.nan) for d in dels]
        return cols

    def _del_columns(self) -> list[str]:
        """``del_REACTION_mM`` of the runs' spectra (:func:`gaussopt.fatigue.run_columns`), in
        the order of the first run that has them; none without spectra."""
        for r in self.runs:
            if r.spectra is not None:
                return list(r.spectra_dels)
        return []

    def pooled_spectra(self):
        """The successful runs' spectra pooled in index order
        (:class:`gaussopt.fatigue.PooledSpectra`), or None if none has spectra."""
        if self.spectra_pool is not None:
            return self.spectra_pool
        with_spectra = [r.spectra for r in self.succeeded if r.spectra is not None]
        if not with_spectra:
            return None
        from ..fatigue import PooledSpectra

        pool = PooledSpectra()
        for s in with_spectra:
            pool.add(s)
        return pool

    def spectra_summary(self, pool) -> dict:
        """``ensemble.json["spectra"]``: the pooled spectra's block (its ``del``: the pooled
        DELs) and ``del_distribution[REACTION][M]``: n, mean, p5, p50, p95 and the 95 %
        confidence interval of the mean of the runs' DELs."""
        pooled = pool.result()
        return {**pooled.summary(), "runs_pooled": pool.runs, "del_distribution": pool.distribution()}

    def band_columns(self) -> dict[str, np.ndarray]:
        """The columns of ``ensemble.csv``: ``t`` and, for each band quantity q,
        ``q_mean`` and ``q_p5 ... q_p95`` over the successful runs (NaN without any)."""
        return band_columns(self.t, self.succeeded)

    def peaks(self) -> dict[str, np.ndarray]:
        """Peak quantity -> (runs,) peaks of the successful runs, in index order."""
        return {q: np.array([r.peaks[q] for r in self.succeeded], dtype=float) for q in PEAK_QUANTITIES}

    def least(self) -> dict[str, np.ndarray]:
        """Least quantity -> (runs,) minima of the successful runs, in index order."""
        return {q: np.array([r.least[q] for r in self.succeeded], dtype=float) for q in LEAST_QUANTITIES}

    def summary(self) -> dict:
        """The content of ``ensemble.json``."""
        peaks = self.peaks()
        finals = {q: np.array([r.final[q] for r in self.succeeded], dtype=float) for q in FINAL_QUANTITIES}
        wall = self.wall_time_s
        return {
            "kind": "ensemble",
            "name": self.name,
            "source": self.source,
            "complete": self.complete,
            "status": self.status,
            "message": self.message,
            "runs": len(self.runs),
            "requested_runs": self.requested,
            "seed": self.seed,
            "realisation_seeds": "run k uses numpy.random.SeedSequence(seed, spawn_key=(k,)).generate_state(1)[0]",
            "random": self.random,
            "workers": self.workers,
            "scheduler": self.scheduler,
            "succeeded": len(self.succeeded),
            "failed": len(self.runs) - len(self.succeeded),
            "failed_runs": [
                {"run": r.index, "seed": r.seed, "status": r.status, "message": r.message, "t_final": r.t_final}
                for r in self.runs if not r.success
            ],
            "wall_time_s": wall,
            "runs_per_s": len(self.runs) / wall if wall > 0 else None,
            "steps_per_run": self.steps_per_run,
            "steps_per_s": len(self.runs) * self.steps_per_run / wall if wall > 0 else None,
            "run_wall_time_s": distribution(np.array([r.wall_time_s for r in self.runs])),
            "run_cpu_time_s": distribution(np.array([r.cpu_time_s for r in self.runs])),
            "band_points": len(self.t),
            "peak_window": {
                "rule": self.window.describe(),
                "from_s": self.window.start, "to_s": self.window.end,
                "empty": sum(1 for r in self.succeeded if not math.isfinite(r.peak_from)),
            },
            "shared_start": {k: sum(1 for r in self.runs if r.start == k) for k in ("reused", "fallback")},
            "rounding_level": dict(self.rounding),
            "peaks": {q: {"unit": PEAK_UNITS[q], **distribution(v), **self._zero(q, v)} for q, v in peaks.items()},
            "least": {q: {"unit": PEAK_UNITS[q], **distribution(v)} for q, v in self.least().items()},
            "final": {q: distribution(v) for q, v in finals.items()},
        }

    def _zero(self, q: str, peaks: np.ndarray) -> dict:
        level = self.rounding.get(q)
        if level is None:
            return {}
        v = peaks[np.isfinite(peaks)]
        return {"zero_to_rounding": bool(v.size and v.max() < level)}

    def figure_inputs(self, outdir) -> dict:
        """The arguments of :func:`gaussopt.output.figures.ensemble.plot_ensemble` by name."""
        return {"band_columns": self.band_columns(), "peaks": self.peaks(), "outdir": str(outdir),
                "title": self.name, "runs": len(self.succeeded), "least": self.least(),
                "rounding": dict(self.rounding), "window": self.window.describe()}

    def plot(self, outdir, figures: Any = None, inputs: dict | None = None) -> list:
        """Write ``ensemble_bands.png``, ``ensemble_loads.png`` and ``ensemble_peaks.png``
        (and with ``inputs["spectra"]`` the pooled spectra's two figures) into ``outdir``: by ``figures`` (a
        :class:`gaussopt.output.figure_process.FigureProcess`, which draws them at once in
        three processes) if given and it answers, else here. ``inputs``: the
        :meth:`figure_inputs` of ``outdir``, if made already (the bands' percentiles take
        1.5 s at 10,000 runs)."""
        inputs = self.figure_inputs(outdir) if inputs is None else inputs
        if figures is not None:
            drawn = figures.draw("ensemble", **inputs)
            if drawn is not None:
                return drawn
        from ..output.figures.ensemble import plot_ensemble  # matplotlib only when plotting

        return plot_ensemble(**inputs)


def runs_columns(runs: list[RunOutcome]) -> dict[str, list]:
    """The rows of ``runs.csv`` of ``runs``, in their order, as columns (``status`` is text)."""
    cols: dict[str, list] = {"run": [], "seed": [], "success": [], "status": []}
    for q in PEAK_QUANTITIES:
        cols[f"{q}_peak"] = []
    for q in LEAST_QUANTITIES:
        cols[f"{q}_min"] = []
    for q in FINAL_QUANTITIES:
        cols[f"{q}_final"] = []
    cols["t_final"], cols["peak_from_s"], cols["peak_to_s"] = [], [], []
    cols["wall_time_s"] = []
    for r in runs:
        cols["run"].append(r.index)
        cols["seed"].append(r.seed)
        cols["success"].append(int(r.success))
        cols["status"].append(r.status)
        for q in PEAK_QUANTITIES:
            cols[f"{q}_peak"].append(r.peaks[q])
        for q in LEAST_QUANTITIES:
            cols[f"{q}_min"].append(r.least[q])
        for q in FINAL_QUANTITIES:
            cols[f"{q}_final"].append(r.final[q])
        cols["t_final"].append(r.t_final)
        cols["peak_from_s"].append(r.peak_from)
        cols["peak_to_s"].append(r.peak_to)
        cols["wall_time_s"].append(r.wall_time_s)
    return cols


def write_outputs(ens: EnsembleResult, outdir: str | os.PathLike[str], plots: bool = True,
                  figures: Any = None) -> list[Path]:
    """Write ``runs.csv``, ``ensemble.csv``, ``ensemble.json`` and (with ``plots``) the
    figures (with spectra: the pooled spectra's tables and figures) into ``outdir``, each
    atomically, ``ensemble.json`` last. An ensemble that did not finish writes the
    runs it finished, and ``ensemble.json`` says ``"complete": false``. ``figures``: the
    process that draws the figures (:class:`gaussopt.output.figure_process.FigureProcess`),
    handed them first so that they are drawn while the tables are written."""
    out = Path(outdir)
    summary = ens.summary()
    pool = ens.pooled_spectra()
    if pool is not None:
        summary["spectra"] = ens.spectra_summary(pool)
        pooled = pool.result()
    inputs = ens.figure_inputs(out) if plots and ens.succeeded else None
    if inputs is not None and pool is not None:
        inputs["spectra"] = {"exceedance": pooled.exceedance_columns(), "units": summary["spectra"]["units"],
                             "distribution": summary["spectra"]["del_distribution"], "dels": pool.dels}
    if figures is not None and inputs is not None:
        figures.submit("ensemble", **inputs)
    paths = [
        write_columns(out / "runs.csv", ens.runs_columns()),
        write_csv(out / "ensemble.csv", inputs["band_columns"] if inputs is not None else ens.band_columns()),
    ]
    if pool is not None:  # the pooled tables (their figures are drawn with the others)
        paths += [write_text_table(out / name, cols) for name, cols in pooled.tables().items() if name != "psd.csv"]
    if inputs is not None:
        paths += ens.plot(out, figures, inputs)
    paths.append(write_json(out / "ensemble.json", summary))  # last: it says what is complete
    return paths
