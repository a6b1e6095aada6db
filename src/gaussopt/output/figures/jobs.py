"""The figures of a command as jobs, for :mod:`gaussopt.output.figure_process`, which draws
them in a second process while the first one writes the tables.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from .ensemble import ensemble_jobs
from .optimization import optimization_jobs
from .run import run_jobs

__all__ = ["figure_jobs"]


def figure_jobs(kind: str, **inputs: Any) -> list[tuple[Path, Callable[[], Path]]]:
    """The figures of a run, an optimisation or an ensemble as jobs.

    Parameters
    ----------
    kind : {"run", "optimization", "ensemble"}
        ``run``: the figures of :func:`gaussopt.output.figures.run.plot_run`
        (``inputs``: ``columns, outdir``); ``optimization``: those of
        :func:`gaussopt.output.figures.optimization.plot_optimization`, ``ensemble``: those
        of :func:`gaussopt.output.figures.ensemble.plot_ensemble` (``inputs``: their
        arguments by name).
    **inputs
        The inputs of the figures.

    Returns
    -------
    list[tuple[pathlib.Path, callable]]
        (file, a call without arguments that writes it and returns its path), in the order
        those functions write them.

    Raises
    ------
    ValueError
        An unknown ``kind``.
    """
    if kind == "run":
        return run_jobs(inputs["columns"], inputs["outdir"])
    if kind == "optimization":
        return optimization_jobs(**inputs)
    if kind == "ensemble":
        return ensemble_jobs(**inputs)
    raise ValueError(f"figure_jobs: unknown kind {kind!r} (expected run, optimization or ensemble)")
