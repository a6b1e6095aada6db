"""Reading back the folders this tool writes, for the report: what kind a folder is
(:func:`folder_kind`), its tables (read whole, or in blocks by :func:`scan_table` with the
statistics of every row: a long run's report stays small) and its JSON documents; a
simulate folder as a :class:`RunFolder` (:func:`load_run`). Every failure is a one-line
:class:`ReportError` naming the file.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...problem import Problem, ProblemError, parse_problem
from ..tables import read_table_file, table_path

RUN_FILES = ("trajectory.csv", "reactions.csv", "summary.json")
"""The files a simulate folder must hold, in the order they are checked (each table as
``.csv`` or ``.parquet``)."""
OPTIMIZE_FILES = ("summary.json", "trajectory.csv", "voltages.csv")
"""The files an optimize folder must hold (``reactions.csv`` is shown when present)."""
ENSEMBLE_FILES = ("ensemble.json",)
"""The file an ensemble folder must hold (``ensemble.csv`` and ``runs.csv`` are shown when
present: an interrupted ensemble may have fewer)."""

TRAJECTORY_NEEDS = ("t", "x", "y", "psi", "V", "Omega", "i1", "i2", "U1", "U2", "stuck1", "stuck2")
"""Columns of a simulation's ``trajectory.csv`` the report reads."""
REACTIONS_NEEDS = (
    "t", "Z", "Z_eq18", "F_lat", "F_lat1", "F_lat2", "F_trac1", "F_trac2",
    "R12_x", "R12_y", "M12", "M_fr1", "M_fr2",
)
"""Columns of ``reactions.csv`` the report reads."""
OPTIMIZE_TRAJECTORY_NEEDS = ("t", "x", "y", "psi", "V", "Omega", "i1", "i2", "U1", "U2")
"""Columns of an optimisation's ``trajectory.csv`` (the collocation grid) the report reads."""

BASE_FIGURES = ("path.png", "speeds.png", "electrical.png")
"""Figures ``simulate`` writes; the report draws any that is missing."""
ROAD_FIGURE, SLIP_FIGURE = "road.png", "slip.png"
"""Figures ``simulate`` writes with a road and with wheel slip (drawn if missing)."""
OPTIMIZE_FIGURES = ("path.png", "voltages.png", "currents.png")
"""Figures ``optimize`` writes; the report draws any that is missing."""
LATERAL_FIGURE = "lateral_force.png"
"""Written by ``optimize`` with the no-skid constraint."""
ENSEMBLE_FIGURES = ("ensemble_bands.png", "ensemble_peaks.png")
"""Figures ``simulate --runs`` writes (drawn if missing); any other ``ensemble_*.png`` in
the folder is shown after them."""
REACTIONS_FIGURE = "reactions.png"
GAUSS_FIGURE = "gauss_Z.png"
ANIMATION = "animation.gif"
"""Embedded when present (written by a later command)."""
HTML_NAME, MARKDOWN_NAME = "report.html", "report.md"



class ReportError(ValueError):
    """A folder cannot be reported on: the one-line message names the folder or file and
    what is wrong with it."""


# =======================================================================================
# Reading folders
# =======================================================================================

FOLDER_HINT = ("a folder written by `gaussopt simulate`, `optimize`, `track`, `identify`, "
               "`simulate --runs N` or `track --runs N`")


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (its whitespace runs as single spaces), or the
    name of its type when it has none."""
    return " ".join(str(exc).split()) or type(exc).__name__


def read_folder_table(path: Path, needs: Sequence[str], min_rows: int = 2) -> dict[str, np.ndarray]:
    """A numeric table of the folder (every reading of one goes through here)."""
    try:
        cols = read_table_file(path)
    except (OSError, ValueError, KeyError) as exc:
        raise ReportError(f"{path}: unreadable: {one_line(exc)}") from None
    missing = [k for k in needs if k not in cols]
    if missing:
        raise ReportError(f"{path}: incomplete: missing columns {', '.join(missing)}")
    n = len(cols["t"]) if "t" in cols else len(next(iter(cols.values()), ()))
    if n < min_rows:
        raise ReportError(f"{path}: incomplete: expected at least {min_rows} rows, got {n}")
    return cols


def read_text_table(path: Path) -> tuple[list[str], list[list[str]]]:
    """A table with text cells (``runs.csv``: its ``status`` is text): header, rows."""
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ReportError(f"{path}: unreadable: {one_line(exc)}") from None
    if not rows or not rows[0]:
        raise ReportError(f"{path}: unreadable: expected a header line of column names, got an empty file")
    header, body = rows[0], rows[1:]
    bad = next((k for k, r in enumerate(body) if len(r) != len(header)), None)
    if bad is not None:
        raise ReportError(f"{path}: unreadable: row {bad + 2} has {len(body[bad])} cells, "
                          f"the header {len(header)}")
    return header, body


def read_json(path: Path) -> dict[str, Any]:
    """A JSON object of the folder (``summary.json``, ``ensemble.json``).

    Raises
    ------
    ReportError
        One line naming the file: unreadable, not JSON, or not an object.
    """
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ReportError(f"{path}: unreadable: {one_line(exc)}") from None
    if not isinstance(data, dict):
        raise ReportError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def need_files(path: Path, names: Sequence[str], kind: str) -> None:
    """Check that the folder ``path`` holds the files ``names`` of a ``kind`` folder.

    Raises
    ------
    ReportError
        One line naming the folder and the missing files.
    """
    missing = [name for name in names if not (path / name).is_file()]
    if missing:
        raise ReportError(f"{path}: not a complete {kind} folder: missing {', '.join(missing)}")


def problem_of(summary: Mapping[str, Any], spath: Path) -> Problem | None:
    """The problem a folder ran, re-validated from its summary's ``problem`` mapping (None
    when the summary has none)."""
    raw = summary.get("problem")
    if not isinstance(raw, dict) or not raw:
        return None
    try:
        return parse_problem(raw, str(summary.get("source", spath)))
    except ProblemError as exc:
        raise ReportError(f"{spath}: problem: {one_line(exc)}") from None


def declared_kind(path: Path) -> tuple[str, Path] | None:
    """The ``kind`` a folder's ``summary.json`` (or ``ensemble.json``) declares, and that
    file; None if neither declares one."""
    for name in ("summary.json", "ensemble.json"):
        doc = path / name
        if doc.is_file():
            try:
                kind = json.loads(doc.read_text(encoding="utf-8")).get("kind")
            except (OSError, ValueError, AttributeError):
                kind = None
            if isinstance(kind, str) and kind:
                return kind, doc
    return None


def folder_kind(folder: str | os.PathLike[str]) -> str:
    """What wrote a folder: ``summary.json``'s (or ``ensemble.json``'s) ``kind`` when it
    has one; else ``ensemble`` with an ``ensemble.json``, ``optimize`` with a
    ``voltages.csv`` or a summary of IPOPT stages, ``simulate`` with a ``summary.json`` or a
    ``trajectory.csv``.

    Raises
    ------
    ReportError
        If the folder does not exist or holds none of these files.
    """
    path = Path(folder)
    if not path.is_dir():
        raise ReportError(f"{path}: not a folder to report on: no such directory")
    declared = declared_kind(path)
    if declared is not None:
        return declared[0]
    if (path / "ensemble.json").is_file():
        return "ensemble"
    if (path / "voltages.csv").is_file():
        return "optimize"
    if (path / "summary.json").is_file() or table_path(path, "trajectory") is not None:
        return "simulate"
    raise ReportError(f"{path}: not a folder gaussopt wrote: no summary.json, trajectory.csv or "
                      f"ensemble.json in it (expected {FOLDER_HINT})")


REPORT_ROWS = 20000
"""At most this many rows of a run (evenly spaced, and the last) are kept for the figures.
The peaks, the slip maxima and the sliding times are taken over every row while the tables
are read in blocks, so the report's memory does not grow with the run's length."""
SCAN_BYTES = 8 << 20
"""Bytes of a table read and parsed at a time."""


@dataclass(frozen=True)
class ColumnStats:
    """What the report needs of one column over every row of a table."""

    peak: float
    """Largest absolute finite value (NaN if there is none)."""
    t: float
    """Time [s] of the first row where it is reached (NaN with ``peak``)."""
    nonzero: int
    """Rows where the value is finite and not 0 (a flag column: the rows it is set)."""


@dataclass(frozen=True)
class ScannedTable:
    """A table read in blocks (:func:`scan_table`)."""

    columns: dict[str, np.ndarray]
    """Every ``every``-th row and the last one, each column (nk,)."""
    rows: int
    """Rows of the table."""
    stats: dict[str, ColumnStats]
    """Every column's (and every derived quantity's) statistics over all the rows."""


def _count_rows(path: Path) -> int:
    """The rows of a table file: Parquet's metadata, or the CSV's line ends but the header."""
    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        return int(pq.ParquetFile(path).metadata.num_rows)
    n = 0
    with open(path, "rb") as fh:
        while chunk := fh.read(SCAN_BYTES):
            n += chunk.count(b"\n")
    return max(n - 1, 0)


def _numbers_in(line: str) -> int:
    """How many numbers a CSV line holds (-1 if a cell is not a number)."""
    try:
        return len([float(c) for c in line.strip().split(",")])
    except ValueError:
        return -1


def _csv_blocks(path: Path, fh) -> Any:
    """(names, then (first line number, block (m, ncol)) ...) of a CSV table, in blocks of
    :data:`SCAN_BYTES`; the values parsed as :func:`gaussopt.output.tables.read_csv` does."""
    names = [c.strip() for c in fh.readline().rstrip("\r\n").split(",")]
    if not names or names == [""]:
        raise ReportError(f"{path}: unreadable: expected a header line of column names, got an empty file")
    yield names
    ncol, n = len(names), 0
    while lines := fh.readlines(SCAN_BYTES):
        lines = [ln for ln in lines if ln.strip()]
        if not lines:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a cell that is no number ends the parse early
            try:
                flat = np.fromstring("".join(lines).replace("\n", ","), sep=",")
            except (ValueError, DeprecationWarning):
                flat = np.empty(0)
        if flat.size != len(lines) * ncol:
            bad = next((k for k, ln in enumerate(lines) if _numbers_in(ln) != ncol), 0)
            raise ReportError(f"{path}: unreadable: line {n + bad + 2}: expected {ncol} numbers, "
                              f"got {lines[bad].strip()[:60]!r}")
        yield flat.reshape(len(lines), ncol)
        n += len(lines)


def _parquet_blocks(path: Path) -> Any:
    """The same as :func:`_csv_blocks` for a Parquet table, in record batches."""
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(path)
    except Exception as exc:  # pyarrow raises its own error types for a damaged file
        raise ReportError(f"{path}: unreadable: {one_line(exc)}") from None
    names = list(pf.schema_arrow.names)
    yield names
    for batch in pf.iter_batches(batch_size=65536):
        yield np.column_stack([batch.column(k).to_numpy(zero_copy_only=False).astype(float)
                               for k in range(len(names))]) if batch.num_rows else np.empty((0, len(names)))


def scan_table(path: Path, needs: Sequence[str], every: int,
               derived: Mapping[str, Callable[[Mapping[str, np.ndarray]], np.ndarray]] | None = None,
               min_rows: int = 2) -> ScannedTable:
    """Read a numeric table (CSV as :func:`gaussopt.output.tables.write_csv` writes it, or
    Parquet) in blocks: keep every ``every``-th row and the last one, and take the
    :class:`ColumnStats` of every column, and of each ``derived`` quantity (name ->
    function of a block's columns), over all the rows.

    Raises
    ------
    ReportError
        If the file cannot be read, lacks a column of ``needs`` or a ``t`` column, has a
        malformed row, or fewer than ``min_rows`` rows.
    """
    path = Path(path)
    derived = dict(derived or {})
    every = max(int(every), 1)
    best: dict[str, list[float]] = {}
    nonzero: dict[str, int] = {}
    parts: list[np.ndarray] = []
    last = None
    n = 0
    try:
        with contextlib.ExitStack() as stack:
            if path.suffix.lower() == ".parquet":
                blocks = _parquet_blocks(path)
            else:
                blocks = _csv_blocks(path, stack.enter_context(open(path, encoding="utf-8", newline="")))
            names = next(blocks)
            if len(set(names)) != len(names):
                raise ReportError(f"{path}: unreadable: expected distinct column names, got {names!r}")
            missing = [k for k in (*needs, "t") if k not in names]
            if missing:
                raise ReportError(f"{path}: incomplete: missing columns {', '.join(dict.fromkeys(missing))}")
            it = names.index("t")
            for block in blocks:
                if not len(block):
                    continue
                cols = {name: block[:, j] for j, name in enumerate(names)}
                cols.update({name: np.asarray(f(cols), dtype=float) for name, f in derived.items()})
                t = block[:, it]
                for name, v in cols.items():
                    mag = np.abs(v)
                    fin = np.isfinite(mag)
                    nonzero[name] = nonzero.get(name, 0) + int(np.count_nonzero(fin & (mag != 0)))
                    if fin.any():
                        k = int(np.argmax(np.where(fin, mag, -np.inf)))
                        if name not in best or mag[k] > best[name][0]:
                            best[name] = [float(mag[k]), float(t[k])]
                idx = np.flatnonzero((n + np.arange(len(block))) % every == 0)
                parts.append(block[idx])
                last = block[-1]
                n += len(block)
    except OSError as exc:
        raise ReportError(f"{path}: unreadable: {one_line(exc)}") from None
    except UnicodeDecodeError as exc:
        raise ReportError(f"{path}: unreadable: {one_line(exc)}") from None
    if n < min_rows:
        raise ReportError(f"{path}: incomplete: expected at least {min_rows} rows, got {n}")
    kept = np.concatenate(parts) if parts else np.empty((0, len(names)))
    if (n - 1) % every:
        kept = np.vstack([kept, last])
    columns = {name: kept[:, j].copy() for j, name in enumerate(names)}
    stats = {name: ColumnStats(*best.get(name, [math.nan, math.nan]), nonzero.get(name, 0))
             for name in (*names, *derived)}
    return ScannedTable(columns=columns, rows=n, stats=stats)


@dataclass(frozen=True)
class RunFolder:
    """The content of a simulate folder, read and checked."""

    path: Path
    trajectory: dict[str, np.ndarray] = field(repr=False)
    """Columns of ``trajectory.csv``, each (nk,): every row, or for a long run (more than
    :data:`REPORT_ROWS` rows) evenly spaced rows and the last one."""
    reactions: dict[str, np.ndarray] = field(repr=False)
    """Columns of ``reactions.csv`` at the same rows, each (nk,)."""
    summary: dict[str, Any] = field(repr=False)
    """``summary.json``."""
    problem: Problem = field(repr=False)
    """The problem that was run, re-validated from ``summary["problem"]``."""
    rows: int = 0
    """Rows of the tables (all of them, however many are kept)."""
    stats: Mapping[str, ColumnStats] = field(default_factory=dict, repr=False)
    """Statistics over every row: the columns of ``trajectory.csv``, then those of
    ``reactions.csv`` (and ``R12`` = hypot(R12_x, R12_y)) by name."""


def load_run(run_dir: str | os.PathLike[str]) -> RunFolder:
    """Read and check a simulate folder, in blocks (see :data:`REPORT_ROWS`).

    Parameters
    ----------
    run_dir : str or os.PathLike
        A folder written by ``gaussopt simulate --out``.

    Returns
    -------
    RunFolder

    Raises
    ------
    ReportError
        If the folder or one of :data:`RUN_FILES` is missing, unreadable or lacks a column
        or key the report needs, or if the two tables differ in length.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise ReportError(f"{path}: not a run folder: no such directory")
    found = {name: table_path(path, Path(name).stem) if name.endswith(".csv") else path / name
             for name in RUN_FILES}
    missing = [name for name, p in found.items() if p is None or not p.is_file()]
    if missing:
        why = ""
        if "summary.json" in missing and found["trajectory.csv"] is not None:
            why = " (the run was stopped before it wrote its summary: run it again into a new folder)"
        raise ReportError(f"{path}: not a complete simulate folder: missing {', '.join(missing)}{why}")
    traj_path, reac_path = found["trajectory.csv"], found["reactions.csv"]
    spath = path / "summary.json"
    summary = read_json(spath)
    rows = summary.get("rows")
    if not isinstance(rows, int) or isinstance(rows, bool) or rows < 1:
        try:
            rows = _count_rows(traj_path)
        except OSError as exc:
            raise ReportError(f"{traj_path}: unreadable: {one_line(exc)}") from None
    every = max(math.ceil(rows / REPORT_ROWS), 1)
    traj = scan_table(traj_path, TRAJECTORY_NEEDS, every)
    reac = scan_table(reac_path, REACTIONS_NEEDS, every,
                      derived={"R12": lambda c: np.hypot(c["R12_x"], c["R12_y"])})
    if traj.rows != reac.rows:
        raise ReportError(
            f"{reac_path}: incomplete: {reac.rows} rows, but {traj_path.name} has {traj.rows}"
        )
    for key in ("problem", "source"):
        if key not in summary:
            raise ReportError(f"{spath}: incomplete: missing key {key!r}")
    problem = problem_of(summary, spath)
    if problem is None:
        raise ReportError(f"{spath}: problem: expected the problem's mapping, got {summary['problem']!r}")
    return RunFolder(path=path, trajectory=traj.columns, reactions=reac.columns, summary=summary,
                     problem=problem, rows=traj.rows, stats={**traj.stats, **reac.stats})
