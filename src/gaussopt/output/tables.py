"""Tables of mixed cells (text, integers, floats), one row per item: written as CSV text,
atomically (:func:`gaussopt.output.files.atomic_write`), floats at 17 significant digits
(:data:`gaussopt.output.files.FLOAT_FORMAT`: each reads back as the same double)."""

from __future__ import annotations

import csv
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .files import FLOAT_FORMAT, atomic_write


def cell(value: Any) -> str:
    """A cell's text: a bool as ``0``/``1``, an integer or a string as it is, anything else
    as a float (``%.17g``: ``nan``, ``inf`` for those)."""
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, np.integer, str)):
        return str(value)
    return FLOAT_FORMAT % value


def write_rows(path: str | os.PathLike[str], names: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """Write a header line of ``names`` and then ``rows`` (each a sequence of cells in the
    order of ``names``, see :func:`cell`) to a CSV file, atomically; return ``path``."""

    def write(fh) -> None:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(names)
        for row in rows:
            w.writerow([cell(v) for v in row])

    return atomic_write(path, write)


def write_columns(path: str | os.PathLike[str], columns: Mapping[str, Sequence[Any]]) -> Path:
    """Write a table given as columns (name -> cells, all of one length) as
    :func:`write_rows` does; return ``path``."""
    names = list(columns)
    return write_rows(path, names, zip(*(columns[k] for k in names)))
