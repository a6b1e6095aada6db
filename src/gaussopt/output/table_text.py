"""Small tables as text: cells formatted by Python (:func:`cell`, :data:`FLOAT_FORMAT`), rows
and columns of them written as CSV (:func:`write_rows`, :func:`write_columns`), and tables
whose ``reaction`` column holds names (:func:`text_table`). The run tables, written by
pyarrow, are in :mod:`gaussopt.output.tables` (which names these too).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_write

__all__ = ["FLOAT_FORMAT", "cell", "text_table", "write_columns", "write_rows", "write_text_table"]

FLOAT_FORMAT = "%.17g"
"""printf format for a float that Python code writes as text (17 significant digits: it
reads back as the same double). The tables are not written this way: pyarrow writes their
floats in the shortest form that reads back exactly
(:func:`gaussopt.output.tables.write_csv`)."""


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
        import csv  # (only for these small tables: 5 ms of start-up)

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


def text_table(columns: Mapping[str, Any]) -> str:
    """A table whose ``reaction`` column holds names, as CSV text: a header, then one line
    per row, floats in the shortest form that reads back as the same double."""
    names = list(columns)
    cols = [list(columns[n]) if n == "reaction" else np.asarray(columns[n], dtype=float).tolist() for n in names]
    lines = [",".join(names)]
    for row in zip(*cols):
        lines.append(",".join(v if isinstance(v, str) else repr(v) for v in row))
    return "\n".join(lines) + "\n"


def write_text_table(path: str | os.PathLike[str], columns: Mapping[str, Any]) -> Path:
    """Write :func:`text_table` to ``path``, atomically (no matplotlib: the load spectra's
    tables are written by processes that draw no figure)."""
    text = text_table(columns)
    return atomic_write(path, lambda fh: fh.write(text))
