"""Reading and checking a measured log: the input of ``gaussopt identify``.

A log is a CSV file with a header line of column names, then one row per sample:

- ``t`` [s], strictly increasing (not necessarily uniform; the first row need not be 0);
- the applied voltages ``U1, U2`` [V]. By default each row's voltages hold until the next
  row (zero-order hold, as ``trajectory.csv`` writes them); ``voltage_hold: linear``
  interpolates between the rows instead;
- any of the measured columns of :data:`gaussopt.problem.specs.LOG_MEASURABLE`, named and
  in the units of ``trajectory.csv``. Other columns are ignored.

Cells: a number, or an empty cell or ``nan`` (any case) for a missing sample. A missing
``t``, ``U1`` or ``U2`` is an error (the model cannot be driven through that row); a
missing sample of a measured column is left out of the fit (a dropout), and the summary
counts the samples each column contributed. Infinite values are errors, and so are
magnitudes, times and steps beyond :data:`MAX_MAGNITUDE`, :data:`MAX_TIME` and
:data:`MAX_LOG_STEP_S` (:func:`check_sizes`). A measured
``psi`` is unwrapped (a jump of more than pi between two finite samples is taken as a
wrap of the angle by 2 pi).

Every error is a :class:`LogError` whose one-line message names the file, and the column
and row where that applies (rows are counted from 1 after the header, as a spreadsheet
shows them less its header line).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..problem.specs import LOG_MEASURABLE, VoltageSchedule

LOG_REQUIRED = ("t", "U1", "U2")
"""Columns every log must have."""
MAX_LOG_BYTES = 200_000_000
"""Larger log files are refused before they are read (about 2.5 million rows of eight
columns: far beyond what one fit can hold, see :data:`gaussopt.estimation.identifier`)."""
MAX_MAGNITUDE = 1e6
"""Larger magnitudes of a voltage or a measured value are refused: no robot log holds
them (1,000 km, 1e6 V, 1e6 A, ...), and they overflow the fit's squares and products."""
MAX_TIME = 1e9
"""[s] larger times are refused (about 30 years)."""
MAX_LOG_STEP_S = 10.0
"""[s] a longer step between two rows is refused: a fit collocates every step at the motor's
electrical time scale (milliseconds), so a gap of hours would need astronomical arrays; cut
the log at the gap instead."""
_MISSING = ("", "nan", "+nan", "-nan")


class LogError(ValueError):
    """A log file is missing or malformed: the one-line message names the file, the column
    and the row."""


@dataclass(frozen=True)
class MeasuredLog:
    """A measured log, read and checked.

    ``t`` (n,) [s]; ``U`` (n, 2) [V]; ``columns`` the measured columns that the log has,
    each (n,) in its unit with NaN for a missing sample (``psi`` unwrapped)."""

    source: str
    t: np.ndarray
    U: np.ndarray
    columns: dict[str, np.ndarray] = field(repr=False)
    hold: str = "zero_order"
    """``zero_order`` or ``linear`` (how the voltages go between the rows)."""

    @property
    def rows(self) -> int:
        """Rows of the log."""
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """Time from the first row to the last [s]."""
        return float(self.t[-1] - self.t[0])

    def schedule(self) -> VoltageSchedule:
        """The logged voltages as a schedule from t = 0 at the log's first row."""
        tt = self.t - self.t[0]
        return VoltageSchedule(tuple(tt.tolist()), tuple(self.U[:, 0].tolist()), tuple(self.U[:, 1].tolist()),
                               hold=self.hold)

    def voltages_at(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 2) [V] at times ``t`` [s] on the log's clock (right-continuous at the
        rows for the zero-order hold)."""
        return self.schedule().at_many(np.asarray(t, dtype=float) - self.t[0])


def _cell(text: str, src: str, name: str, row: int) -> float:
    s = text.strip()
    if s.lower() in _MISSING:
        return math.nan
    try:
        v = float(s)
    except ValueError:
        raise LogError(f"{src}: row {row}, column {name!r}: expected a number, got {s[:40]!r}") from None
    if math.isinf(v):
        raise LogError(f"{src}: row {row}, column {name!r}: expected a finite number or a missing sample "
                       f"(empty or nan), got {s[:40]!r}")
    return v


def read_log(path: str | os.PathLike[str], measured: tuple[str, ...], hold: str = "zero_order") -> MeasuredLog:
    """Read a log file and check it for a fit that uses the columns ``measured``.

    Parameters
    ----------
    path : path of the CSV file
    measured : tuple of str
        The columns the fit uses (each must be in the log, with at least one sample).
    hold : str
        ``zero_order`` or ``linear``.

    Returns
    -------
    MeasuredLog

    Raises
    ------
    LogError
        One line naming the file (and the column and row): an unreadable or empty file, a
        missing ``t``, ``U1``, ``U2`` or measured column, a duplicate column name, a row
        with the wrong number of cells, a cell that is not a number, an infinite value, a
        missing ``t``/``U1``/``U2``, times that do not increase, fewer than two rows, a
        time beyond :data:`MAX_TIME`, a step beyond :data:`MAX_LOG_STEP_S`, a value beyond
        :data:`MAX_MAGNITUDE`, or a measured column without any sample.
    """
    p = Path(path)
    src = str(path)
    if p.is_dir():
        raise LogError(f"{src}: expected a log file (CSV), got a directory")
    if not p.is_file():
        raise LogError(f"{src}: expected an existing log file (CSV), got no such file")
    try:
        size = p.stat().st_size
        if size > MAX_LOG_BYTES:
            raise LogError(f"{src}: expected a log of at most {MAX_LOG_BYTES} bytes, got {size} bytes")
        text = p.read_bytes().decode("utf-8-sig")  # a byte-order mark is not a column name
    except UnicodeDecodeError as err:
        raise LogError(f"{src}: expected a UTF-8 text file, got an undecodable byte at offset {err.start}") from None
    except OSError as err:
        raise LogError(f"{src}: expected a readable file, got {' '.join(str(err.strerror or err).split())}") from None
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines or not lines[0].strip():
        raise LogError(f"{src}: expected a header line of column names (t, U1, U2, ...), got an empty file")
    names = [n.strip() for n in lines[0].split(",")]
    seen: dict[str, int] = {}
    for k, n in enumerate(names):
        if n in seen:
            raise LogError(f"{src}: column {n!r}: expected distinct column names, got it twice "
                           f"(columns {seen[n] + 1} and {k + 1})")
        seen[n] = k
    for n in LOG_REQUIRED:
        if n not in seen:
            raise LogError(f"{src}: column {n!r}: missing (a log needs t, U1, U2; it has {', '.join(names)})")
    for n in measured:
        if n not in seen:
            raise LogError(f"{src}: column {n!r}: missing (identify.measured lists it; the log has "
                           f"{', '.join(names)})")
    wanted = [n for n in (*LOG_REQUIRED, *LOG_MEASURABLE) if n in seen]
    cols = {n: np.empty(len(lines) - 1) for n in wanted}
    width = len(names)
    for i, line in enumerate(lines[1:], start=1):
        cells = line.split(",")
        if len(cells) != width:
            raise LogError(f"{src}: row {i}: expected {width} cells (as the header has), got {len(cells)}")
        for n in wanted:
            cols[n][i - 1] = _cell(cells[seen[n]], src, n, i)
    n_rows = len(lines) - 1
    if n_rows < 2:
        raise LogError(f"{src}: expected at least 2 rows of samples, got {n_rows}")
    for n in LOG_REQUIRED:
        bad = np.flatnonzero(np.isnan(cols[n]))
        if bad.size:
            raise LogError(f"{src}: row {bad[0] + 1}, column {n!r}: expected a number (a missing t, U1 or U2 "
                           "leaves the model undriven), got a missing sample")
    t = cols["t"]
    dt = np.diff(t)
    bad = np.flatnonzero(~(dt > 0.0))
    if bad.size:
        k = int(bad[0]) + 1
        raise LogError(f"{src}: row {k + 1}, column 't': expected a time greater than row {k}'s "
                       f"t = {float(t[k - 1])!r}, got {float(t[k])!r}")
    check_sizes(src, cols, t)
    measured_cols: dict[str, np.ndarray] = {}
    for n in LOG_MEASURABLE:
        if n not in cols:
            continue
        v = cols[n]
        if n in measured and not np.isfinite(v).any():
            raise LogError(f"{src}: column {n!r}: expected at least one sample, got only missing ones")
        if n == "psi" and np.isfinite(v).sum() > 1:
            ok = np.isfinite(v)
            v = v.copy()
            v[ok] = np.unwrap(v[ok])
        measured_cols[n] = v
    U = np.column_stack([cols["U1"], cols["U2"]])
    return MeasuredLog(source=src, t=t, U=U, columns=measured_cols, hold=hold)


def check_sizes(src: str, cols: dict[str, np.ndarray], t: np.ndarray) -> None:
    """Raise :class:`LogError` for, with one line, times beyond :data:`MAX_TIME`, steps beyond
    :data:`MAX_LOG_STEP_S` and values beyond :data:`MAX_MAGNITUDE` in the columns ``cols``
    (one line naming the row and column): checked before any array is sized by them."""
    big = np.flatnonzero(np.abs(t) > MAX_TIME)
    if big.size:
        raise LogError(f"{src}: row {big[0] + 1}, column 't': expected a time within +-{MAX_TIME:g} s, "
                       f"got {float(t[big[0]])!r}")
    dt = np.diff(t)
    gap = np.flatnonzero(dt > MAX_LOG_STEP_S)
    if gap.size:
        k = int(gap[0]) + 1
        raise LogError(f"{src}: row {k + 1}, column 't': expected steps of at most {MAX_LOG_STEP_S:g} s between "
                       f"rows, got {float(dt[k - 1]):.6g} s after row {k} (times in another unit, or a gap: cut "
                       "the log there)")
    for n, v in cols.items():
        if n == "t":
            continue
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero(np.abs(v) > MAX_MAGNITUDE)
        if bad.size:
            raise LogError(f"{src}: row {bad[0] + 1}, column {n!r}: expected a magnitude of at most "
                           f"{MAX_MAGNITUDE:g} (in SI units), got {float(v[bad[0]])!r}")
