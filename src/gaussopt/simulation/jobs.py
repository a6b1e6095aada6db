"""An ensemble's jobs: the seed of each realisation, and its runs in batches.

Realisation k of an ensemble seeded S uses the seed :func:`realisation_seed` (S, k), so its
numbers depend on (S, k) alone. The runs travel in batches (:class:`RunBatch`), handed out
in index order by a :class:`gaussopt.runtime.tasks.Batcher` (:func:`run_batcher`) sized from the
measured run time; a worker runs a batch with :func:`run_batch`, this process with
:func:`run_here`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from ..runtime.tasks import Batcher
from .realisation import PeakWindow, ProblemFile, RunJob, RunOutcome, lost_outcome, run_realisation


def realisation_seed(seed: int, index: int) -> int:
    """The seed of realisation ``index`` of an ensemble seeded ``seed``: the first word of
    ``numpy.random.SeedSequence(seed, spawn_key=(index,))`` (that is,
    ``SeedSequence(seed).spawn(N)[index]`` for any N > index), an int in [0, 2**32)."""
    return int(np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(1)[0])


@dataclass(frozen=True)
class RunBatch:
    """Consecutive runs sent to a worker in one message."""

    problem: ProblemFile
    runs: tuple[tuple[int, int], ...]
    """(index, seed) of each run."""
    t_band: np.ndarray
    window: PeakWindow = PeakWindow()

    @property
    def items(self) -> tuple[tuple[int, int], ...]:
        """The batch's items (:class:`gaussopt.runtime.tasks.Batcher`): its runs."""
        return self.runs

    def job(self, run: tuple[int, int]) -> RunJob:
        """The job of one run (index, seed) of the batch."""
        return RunJob(self.problem, run[0], run[1], self.t_band, self.window)

    def jobs(self) -> list[RunJob]:
        return [self.job(run) for run in self.runs]


def run_batch(batch: RunBatch) -> list[RunOutcome]:
    """:func:`gaussopt.simulation.realisation.run_realisation` of each run of a batch, in
    order (what a worker does)."""
    return [run_realisation(job) for job in batch.jobs()]


def run_here(batch: RunBatch, should_stop: Callable[[], bool]) -> Iterator[RunOutcome]:
    """The runs of a batch one by one in this process, polling ``should_stop`` between
    their steps."""
    for job in batch.jobs():
        yield run_realisation(job, should_stop)


def unfinished(outcome: RunOutcome) -> bool:
    """A run stopped half way (not kept)."""
    return outcome.status == "interrupted"


def run_batcher(problem: ProblemFile, runs: list[tuple[int, int]], t_band: np.ndarray,
                window: PeakWindow) -> Batcher:
    """The batches of an ensemble's runs, (index, seed) each, in index order."""
    template = RunBatch(problem, (), t_band, window)

    def make(items: tuple) -> RunBatch:
        return RunBatch(problem, items, t_band, window)

    def lost(run: tuple[int, int], message: str) -> RunOutcome:
        return lost_outcome(template.job(run), message)

    return Batcher(runs, make, lost)
