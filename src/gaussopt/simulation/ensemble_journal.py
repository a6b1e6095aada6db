"""The journal of an ensemble under way: ``runs.journal.csv`` in the output folder, one row
of ``runs.csv`` (the same columns and cells, the runs' DELs ``del_REACTION_mM`` with a
``spectra`` section included) appended per finished run as it arrives, in
the order the runs finish, each row flushed to the file system at once. A command killed
half way (SIGKILL, a lost machine), or whose last writes fail, leaves the runs it finished
there; a command that writes its outputs removes the journal, as ``runs.csv`` then holds
every run in index order.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from pathlib import Path

from ..output.tables import cell
from .ensemble_result import runs_columns
from .realisation import RunOutcome

JOURNAL_NAME = "runs.journal.csv"
"""The journal's file name in the output folder."""


class RunJournal:
    """Appends each finished run to ``folder/runs.journal.csv`` (:data:`JOURNAL_NAME`),
    flushed and synced row by row; the header is written with the first run.

    Parameters
    ----------
    folder : the ensemble's output folder (it must exist).
    del_columns : the ``del_REACTION_mM`` columns of the problem's spectra
        (:func:`gaussopt.simulation.realisation.spectra_del_columns`), NaN for a run
        without them.
    """

    def __init__(self, folder: str | os.PathLike[str], del_columns: Sequence[str] = ()):
        self.path = Path(folder) / JOURNAL_NAME
        self.del_columns = tuple(del_columns)
        self.fh = None
        self.writer = None
        self.rows = 0

    def add(self, outcome: RunOutcome) -> None:
        """Append the row of ``outcome`` and put it on disk."""
        cols = runs_columns([outcome])
        dels = outcome.spectra_dels
        for name in self.del_columns:
            cols[name] = [dels.get(name, math.nan)]
        if self.fh is None:
            self.fh = open(self.path, "w", encoding="utf-8", newline="")
            self.writer = csv.writer(self.fh, lineterminator="\n")
            self.writer.writerow(list(cols))
        self.writer.writerow([cell(v[0]) for v in cols.values()])
        self.fh.flush()
        os.fsync(self.fh.fileno())
        self.rows += 1

    def close(self, remove: bool) -> None:
        """Close the file; remove it too when ``remove`` (the outputs hold every run)."""
        if self.fh is not None:
            self.fh.close()
            self.fh = None
        if remove:
            self.path.unlink(missing_ok=True)
