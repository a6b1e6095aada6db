"""The load spectra of one run, accumulated as its rows come (every row, before the
tables' ``every`` decimation) and written into its folder at the end: ``spectra.csv``,
``range_mean.csv``, ``psd.csv``, ``road_psd.csv`` (a run on a road), the figures and the
``spectra`` block of ``summary.json`` (:meth:`gaussopt.fatigue.SpectraResult.summary`).

The same for every command that has a run's rows: ``simulate`` (its run writer),
``track`` (the tracked run) and ``identify`` (the reactions along the log).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..fatigue import (
    LoadSpectra, RoadProfile, SpectraResult, Travelled, missing_columns, road_class, road_psd_columns, road_step,
    rounding_gates,
)
from ..problem.specs import Problem


class RunSpectra:
    """The spectra of a run of ``problem`` (whose ``spectra`` section is set).

    Parameters
    ----------
    problem : Problem
        The problem; its ``spectra`` section gives the settings, its road (if any) the
        default ``F_susp`` and the road's PSD.
    available : iterable of str
        The columns of the run's reactions table (the defaults take ``N_casters`` only
        where the table has it).
    psd : bool
        Whether to estimate the PSDs (False for rows that are not uniformly sampled).
    road_psd : bool
        Whether to estimate the realised road's PSD from the trajectory's ``s``, ``h``.

    Raises
    ------
    ValueError
        If a reaction the section names is not among ``available`` (one line naming the key).
    """

    def __init__(self, problem: Problem, available: Iterable[str], psd: bool = True, road_psd: bool = True) -> None:
        spec = problem.spectra
        dist = problem.disturbances
        self.road = dist.road if dist is not None else None
        have = tuple(available)
        self.reactions = spec.reactions_for(self.road is not None, have)
        lack = missing_columns(self.reactions, have)
        if lack:
            raise ValueError(f"spectra.reactions: the run's reactions have no column {', '.join(lack)}")
        self.spec = spec
        gates = rounding_gates(sum(problem.robot.static_loads()), self.reactions)
        self.counts = LoadSpectra(spec, self.reactions, psd=psd, gates=gates)
        self.travelled = Travelled(spec.start) if spec.reference_distance is not None else None
        self.profile = RoadProfile(road_step(self.road)) if self.road is not None and road_psd else None

    def add(self, trajectory: Mapping[str, np.ndarray] | None, reactions: Mapping[str, np.ndarray]) -> None:
        """Count a block of rows: its trajectory columns (``t``, ``V``, and ``s``, ``h`` on
        a road; None when there are none) and its reaction columns."""
        self.counts.feed(reactions)
        if trajectory is None:
            return
        if self.travelled is not None:
            self.travelled.feed(trajectory["t"], trajectory["V"])
        if self.profile is not None and "s" in trajectory and "h" in trajectory:
            self.profile.feed(trajectory["s"], trajectory["h"])

    def finish(self) -> SpectraResult:
        """The results (:meth:`gaussopt.fatigue.LoadSpectra.finish`; raises its
        :class:`gaussopt.fatigue.SpectraError`)."""
        return self.counts.finish(self.travelled.distance if self.travelled is not None else None)

    def write(self, out: str | Path, result: SpectraResult, figures: bool = True) -> tuple[dict[str, Any], list[Path]]:
        """Write the run's spectra files (and figures) into ``out``; the ``spectra`` block
        for ``summary.json`` and the paths written."""
        from ..output.figures.spectra import write_spectra

        summary = result.summary()
        klass = road_class(self.road)
        road = road_psd_columns(*self.profile.result(), klass) if self.profile is not None else None
        files = write_spectra(out, result.tables(), None, result.exceedance_columns(), summary["units"],
                              road, klass, figures=figures)
        return summary, files
