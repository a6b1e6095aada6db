"""The report of a folder this tool wrote: one self-contained HTML page and a Markdown twin.

``write_report(folder)`` finds what kind of folder it is (:func:`folder_kind`:
``summary.json``'s ``kind`` when it has one, else inferred from the files) and hands it to
the page builder of that kind (:data:`REPORT_KINDS`):

* ``simulate`` (:func:`simulate_page`), a run of ``gaussopt simulate --out``: the problem
  (the robot's parameters with the seed's symbols, long names and units; the derived m, J,
  c, L/R, static loads and friction bounds; the initial state and voltage schedule; the
  disturbances: road and suspension, payloads, seed), the run's status, the figures
  (road.png and slip.png too), the peak values of |R12|, |M12|, |F_lat|, |i1|, |i2| and
  when they occur, the energy balance, the wheel slip and the friction events, each named
  by its contact (rolling friction of a wheel; with slip long1, long2, lateral) and kind;
* ``optimize`` (:func:`optimize_page`), a result of ``gaussopt optimize --out``: the result
  and its replay in the exact simulator, the IPOPT stages, the settings and target, the
  robot, the path against the target, the voltages, the currents, the reactions on the
  collocation grid (``reactions.csv``) and their peaks, the voltage knots;
* ``ensemble`` (:func:`ensemble_page`), a folder of ``gaussopt simulate --runs N``: the
  ensemble's settings and outcome, the band and peak figures, the distributions of the
  peaks and of the final state, the bands' widest spread, the failed runs and the runs
  table (whatever columns ``runs.csv`` has).

A new kind of folder (a tracking or identification run) gets its own module with a builder
``<kind>_page(folder) -> Page`` made of the blocks below, and is passed to
:func:`write_report` in ``kinds`` (the command line does it), with ``"kind": "<kind>"`` in
its ``summary.json``.

Each builder draws the figures its page needs that are missing (the reaction figures are
always drawn again). ``report.html`` is a single file that opens offline: the figures (and
``animation.gif`` if the folder has one) are embedded as base64 ``data:`` URIs, the CSS is
inline, and there are no scripts, fonts or links to anything outside the page. It reads on
a narrow screen: tables scroll sideways in their own frame and their long names wrap, and
a figure is never shown narrower than :data:`MIN_IMAGE_SCALE` of its pixel width, so that
its text stays legible (a wider figure scrolls in its frame). ``report.md`` has the same
content, referring to the image files by relative name.

Every file is written atomically (:mod:`gaussopt.output.files`). A missing or unreadable
input raises :class:`ReportError` with a one-line message naming the file.

The page is built once as a list of blocks (:class:`Heading`, :class:`Paragraph`,
:class:`Table`, :class:`Image`) and rendered twice, by :func:`render_html` and
:func:`render_markdown`; nothing about the run is computed in the renderers.
"""

from __future__ import annotations

import base64
import contextlib
import csv
import html
import json
import math
import os
import struct
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import numpy as np

from ..problem import DESCRIBE_UNITS, Problem, ProblemError, describe, parse_problem
from ..problem.specs import BumpsSpec, Iso8608Spec, TableSpec
from . import plotting
from .files import atomic_write, read_table_file, save_figure, table_path

__all__ = [
    "FOLDER_KINDS",
    "Heading",
    "Image",
    "Page",
    "Paragraph",
    "Peak",
    "REPORT_KINDS",
    "Report",
    "ReportError",
    "RunFolder",
    "Table",
    "build_blocks",
    "ensemble_page",
    "folder_kind",
    "load_run",
    "optimize_page",
    "peak_values",
    "render_html",
    "render_markdown",
    "simulate_page",
    "write_report",
]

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

MAX_TABLE_ROWS = 200
"""Longer tables (events, voltage knots, runs) are cut here, with a note saying how many
rows were left out."""

MIN_IMAGE_SCALE = 0.71
"""The narrowest a figure is shown, as a fraction of its pixel width. The smallest text of
the figures is matplotlib's ``small`` (8.33 pt, legends) at 110 dpi, 12.7 px in the PNG;
at 0.71 of the PNG's width it is still 9 CSS px. A screen narrower than that scrolls the
figure sideways in its frame instead of shrinking its text to 5 px."""

_MIME = {".png": "image/png", ".gif": "image/gif"}
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class ReportError(ValueError):
    """A folder cannot be reported on: the one-line message names the folder or file and
    what is wrong with it."""


# =======================================================================================
# Reading folders
# =======================================================================================

FOLDER_HINT = ("a folder written by `gaussopt simulate --out`, `gaussopt optimize --out` or "
               "`gaussopt simulate --runs N --out`")


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _read_table(path: Path, needs: Sequence[str], min_rows: int = 2) -> dict[str, np.ndarray]:
    """A numeric table of the folder (every reading of one goes through here)."""
    try:
        cols = read_table_file(path)
    except (OSError, ValueError, KeyError) as exc:
        raise ReportError(f"{path}: unreadable: {_one_line(exc)}") from None
    missing = [k for k in needs if k not in cols]
    if missing:
        raise ReportError(f"{path}: incomplete: missing columns {', '.join(missing)}")
    n = len(cols["t"]) if "t" in cols else len(next(iter(cols.values()), ()))
    if n < min_rows:
        raise ReportError(f"{path}: incomplete: expected at least {min_rows} rows, got {n}")
    return cols


def _read_text_table(path: Path) -> tuple[list[str], list[list[str]]]:
    """A table with text cells (``runs.csv``: its ``status`` is text): header, rows."""
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ReportError(f"{path}: unreadable: {_one_line(exc)}") from None
    if not rows or not rows[0]:
        raise ReportError(f"{path}: unreadable: expected a header line of column names, got an empty file")
    header, body = rows[0], rows[1:]
    bad = next((k for k, r in enumerate(body) if len(r) != len(header)), None)
    if bad is not None:
        raise ReportError(f"{path}: unreadable: row {bad + 2} has {len(body[bad])} cells, "
                          f"the header {len(header)}")
    return header, body


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ReportError(f"{path}: unreadable: {_one_line(exc)}") from None
    if not isinstance(data, dict):
        raise ReportError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _need_files(path: Path, names: Sequence[str], kind: str) -> None:
    missing = [name for name in names if not (path / name).is_file()]
    if missing:
        raise ReportError(f"{path}: not a complete {kind} folder: missing {', '.join(missing)}")


def _problem_of(summary: Mapping[str, Any], spath: Path) -> Problem | None:
    """The problem a folder ran, re-validated from its summary's ``problem`` mapping (None
    when the summary has none)."""
    raw = summary.get("problem")
    if not isinstance(raw, dict) or not raw:
        return None
    try:
        return parse_problem(raw, str(summary.get("source", spath)))
    except ProblemError as exc:
        raise ReportError(f"{spath}: problem: {_one_line(exc)}") from None


def _declared_kind(path: Path) -> tuple[str, Path] | None:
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
    declared = _declared_kind(path)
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
    :data:`SCAN_BYTES`; the values parsed as :func:`gaussopt.output.files.read_csv` does."""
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
        raise ReportError(f"{path}: unreadable: {_one_line(exc)}") from None
    names = list(pf.schema_arrow.names)
    yield names
    for batch in pf.iter_batches(batch_size=65536):
        yield np.column_stack([batch.column(k).to_numpy(zero_copy_only=False).astype(float)
                               for k in range(len(names))]) if batch.num_rows else np.empty((0, len(names)))


def scan_table(path: Path, needs: Sequence[str], every: int,
               derived: Mapping[str, Callable[[Mapping[str, np.ndarray]], np.ndarray]] | None = None,
               min_rows: int = 2) -> ScannedTable:
    """Read a numeric table (CSV as :func:`gaussopt.output.files.write_csv` writes it, or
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
        raise ReportError(f"{path}: unreadable: {_one_line(exc)}") from None
    except UnicodeDecodeError as exc:
        raise ReportError(f"{path}: unreadable: {_one_line(exc)}") from None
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
    summary = _read_json(spath)
    rows = summary.get("rows")
    if not isinstance(rows, int) or isinstance(rows, bool) or rows < 1:
        try:
            rows = _count_rows(traj_path)
        except OSError as exc:
            raise ReportError(f"{traj_path}: unreadable: {_one_line(exc)}") from None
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
    problem = _problem_of(summary, spath)
    if problem is None:
        raise ReportError(f"{spath}: problem: expected the problem's mapping, got {summary['problem']!r}")
    return RunFolder(path=path, trajectory=traj.columns, reactions=reac.columns, summary=summary,
                     problem=problem, rows=traj.rows, stats={**traj.stats, **reac.stats})


# =======================================================================================
# What the report says
# =======================================================================================


@dataclass(frozen=True)
class Peak:
    """The largest absolute value of one quantity over a run."""

    key: str
    """Identifier (``R12``, ``M12``, ``F_lat``, ``i1``, ``i2``)."""
    label: str
    """What it is, e.g. ``|R12| = hypot(R12_x, R12_y)``."""
    value: float
    """The peak of the absolute value (NaN if the column has no finite value)."""
    unit: str
    t: float
    """Time [s] of the first sample where it is reached (NaN with ``value``)."""


def _peak(key: str, label: str, unit: str, t: np.ndarray, values: np.ndarray) -> Peak:
    mag = np.abs(np.asarray(values, dtype=float))
    if not np.isfinite(mag).any():
        return Peak(key, label, math.nan, unit, math.nan)
    k = int(np.nanargmax(np.where(np.isfinite(mag), mag, -np.inf)))
    return Peak(key, label, float(mag[k]), unit, float(t[k]))


def reaction_peaks(reactions: Mapping[str, np.ndarray], trajectory: Mapping[str, np.ndarray]) -> list[Peak]:
    """Peaks of |R12| (eq. 19, ``hypot(R12_x, R12_y)``), |M12|, |F_lat| (from the columns
    of ``reactions.csv``) and |i1|, |i2| (``trajectory.csv``), in that order."""
    r, tr = reactions, trajectory
    t = r["t"]
    peaks = [
        _peak("R12", "|R12| = hypot(R12_x, R12_y), wheels on the platform at A", "N",
              t, np.hypot(r["R12_x"], r["R12_y"])),
        _peak("M12", "|M12|, their moment about A", "N m", t, r["M12"]),
        _peak("F_lat", "|F_lat|, ground's lateral force on the axle", "N", t, r["F_lat"]),
        _peak("i1", "|i1|, current of motor 1 (right)", "A", tr["t"], tr["i1"]),
        _peak("i2", "|i2|, current of motor 2 (left)", "A", tr["t"], tr["i2"]),
    ]
    return peaks


def peak_values(run: RunFolder) -> list[Peak]:
    """Peaks of |R12| (eq. 19, ``hypot(R12_x, R12_y)``), |M12|, |F_lat|, |i1| and |i2| of a
    simulate folder, over every row (from its :attr:`RunFolder.stats`; without them, of
    the rows it holds, :func:`reaction_peaks`).

    Returns
    -------
    list[Peak]
        In that order.
    """
    peaks = reaction_peaks(run.reactions, run.trajectory)
    if run.stats:
        peaks = [Peak(p.key, p.label, run.stats[p.key].peak, p.unit, run.stats[p.key].t) for p in peaks]
    # the run's own peaks, taken from every step: its tables may keep only every K-th row
    recorded = run.summary.get("peaks")
    if isinstance(recorded, Mapping):
        for k, p in enumerate(peaks):
            rec = recorded.get(p.key)
            if isinstance(rec, Mapping) and isinstance(rec.get("value"), (int, float)):
                when = rec.get("t")
                peaks[k] = Peak(p.key, p.label, float(rec["value"]), p.unit,
                                float(when) if isinstance(when, (int, float)) else math.nan)
    return peaks


def _energy_balance(run: RunFolder) -> dict[str, float]:
    """The run's energy balance as ``summary.json`` records it (empty if it does not: the
    table then shows no values)."""
    eb = run.summary.get("energy_balance")
    return eb if isinstance(eb, dict) else {}


# =======================================================================================
# The document: blocks rendered to HTML and Markdown
# =======================================================================================


@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2
    anchor: str = ""


@dataclass(frozen=True)
class Paragraph:
    text: str


@dataclass(frozen=True)
class Table:
    """A table of text cells. ``numeric`` marks the columns to right-align; ``row_data``
    (one mapping per row, optional) becomes ``data-*`` attributes of the HTML rows, so
    that programs can read exact values (``repr`` of floats) out of the page."""

    anchor: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    numeric: tuple[int, ...] = ()
    row_data: tuple[Mapping[str, str], ...] = ()
    note: str = ""


@dataclass(frozen=True)
class Image:
    file: str
    """File name in the run folder."""
    alt: str
    caption: str = ""


Block = Union[Heading, Paragraph, Table, Image]


@dataclass(frozen=True)
class Page:
    """What a page builder (:data:`REPORT_KINDS`) makes of a folder."""

    blocks: tuple[Block, ...]
    figures: tuple[Path, ...] = ()
    """The figures it drew into the folder."""


def _fmt(value: Any) -> str:
    """A cell: floats with 6 significant digits, None as 'n/a'."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return "n/a" if not math.isfinite(value) else f"{float(value):.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def _cut(rows: list[tuple[str, ...]], what: str) -> tuple[tuple[tuple[str, ...], ...], str]:
    if len(rows) <= MAX_TABLE_ROWS:
        return tuple(rows), ""
    return tuple(rows[:MAX_TABLE_ROWS]), f"First {MAX_TABLE_ROWS} of {len(rows)} {what} shown."


def _figure_blocks(figures: Sequence[tuple[str, str, str]], have: set[str]) -> list[Block]:
    blocks: list[Block] = [Heading("Figures", anchor="figures-section")]
    for name, title, caption in figures:
        if name in have:
            blocks += [Heading(title, level=3), Image(name, title, caption)]
    return blocks


_PARAMETERS = (
    # symbol, long name in the problem file, meaning, unit, value from the Robot
    ("m1", "robot.platform.mass", "platform mass (without the driving wheels)", "kg",
     lambda rb: rb.platform.mass),
    ("J1", "robot.platform.yaw_inertia", "platform yaw inertia about C1", "kg m^2",
     lambda rb: rb.platform.yaw_inertia),
    ("a", "robot.platform.com_offset", "A to C1, along the heading", "m",
     lambda rb: rb.platform.com_offset),
    ("b", "robot.platform.wheelbase", "A to the front casters' axle", "m",
     lambda rb: rb.platform.wheelbase),
    ("l", "robot.wheels.half_track", "half track", "m", lambda rb: rb.wheels.half_track),
    ("r", "robot.wheels.radius", "wheel radius", "m", lambda rb: rb.wheels.radius),
    ("mk", "robot.wheels.mass", "mass of one driving wheel", "kg", lambda rb: rb.wheels.mass),
    ("Jy", "robot.wheels.spin_inertia", "spin inertia of one driving wheel", "kg m^2",
     lambda rb: rb.wheels.spin_inertia),
    ("Jz", "robot.wheels.yaw_inertia", "yaw inertia of one driving wheel", "kg m^2",
     lambda rb: rb.wheels.yaw_inertia),
    ("n", "robot.motors.gear_ratio", "gear ratio", "-", lambda rb: rb.motors.gear_ratio),
    ("c", "robot.motors.constant", "motor constant (eq. 14-16)", "V s/rad",
     lambda rb: rb.motors.constant),
    ("R", "robot.motors.resistance", "armature resistance", "ohm",
     lambda rb: rb.motors.resistance),
    ("L", "robot.motors.inductance", "armature inductance", "H",
     lambda rb: rb.motors.inductance),
    ("mu_n", "robot.resistance.linear", "linear road resistance", "N s/m",
     lambda rb: rb.resistance_linear),
    ("mu_b", "robot.resistance.angular", "angular road resistance", "N m s",
     lambda rb: rb.resistance_angular),
    ("delta", "robot.rolling_friction", "rolling friction coefficient (eq. 16)", "m",
     lambda rb: rb.rolling_friction),
    ("mu", "robot.slip_friction", "tyre-road friction coefficient of wheel slip (0: no slip)", "-",
     lambda rb: rb.slip_friction),
    ("g", "robot.gravity", "gravity", "m/s^2", lambda rb: rb.gravity),
)

_DERIVED = (
    ("m", "reduced mass (eq. 14), m1 + 2 (Jy + mk r^2)/r^2"),
    ("J", "reduced yaw inertia about A (eq. 14)"),
    ("c", "motor constant"),
    ("electrical_time_constant", "L/R, electrical time constant"),
    ("N1", "static load on wheel 1 (right)"),
    ("N2", "static load on wheel 2 (left)"),
    ("N_casters", "static load on the casters"),
    ("friction_bound_1", "friction bound delta N1 (eq. 16)"),
    ("friction_bound_2", "friction bound delta N2 (eq. 16)"),
    ("breakaway_voltage_1", "breakaway voltage R delta N1 / (n c), wheel 1"),
    ("breakaway_voltage_2", "breakaway voltage R delta N2 / (n c), wheel 2"),
)

_ENERGY = (
    ("electrical_in", "electrical energy in, int U i dt", "J"),
    ("copper_loss", "copper loss, int R i^2 dt", "J"),
    ("road_resistance", "road resistance (mu_n, mu_b)", "J"),
    ("rolling_friction", "rolling friction (eq. 16)", "J"),
    ("slip_friction", "sliding contacts (wheel slip)", "J"),
    ("kinetic_change", "change of kinetic energy", "J"),
    ("load_change", "kinetic energy added when the load lands (< 0: lost in the impact)", "J"),
    ("payload_drive", "work of the moving payload's drive (counted as input)", "J"),
    ("magnetic_change", "change of magnetic energy L i^2 / 2", "J"),
    ("residual", "residual: in - (losses + changes)", "J"),
    ("relative_residual", "relative residual |residual| / in", "-"),
)

_INITIAL = (("x", "m"), ("y", "m"), ("psi", "rad"), ("V", "m/s"), ("Omega", "rad/s"),
            ("i1", "A"), ("i2", "A"), ("phi1", "rad"), ("phi2", "rad"))


def _parameter_table(problem: Problem, derived: Mapping[str, Any]) -> Table:
    rb = problem.robot
    rows = []
    for sym, long_name, meaning, unit, get in _PARAMETERS:
        if sym == "c" and derived.get("c_from_datasheet"):
            long_name, meaning = "robot.motors.datasheet", "motor constant, from the datasheet by eq. 15"
        rows.append((sym, long_name, meaning, _fmt(get(rb)), unit))
    return Table("parameters", ("symbol", "long name", "meaning", "value", "unit"),
                 tuple(rows), numeric=(3,))


def _derived_table(derived: Mapping[str, Any]) -> Table:
    rows = tuple(
        (key, meaning, _fmt(derived.get(key)), DESCRIBE_UNITS.get(key, ""))
        for key, meaning in _DERIVED if key in derived
    )
    return Table("derived", ("quantity", "meaning", "value", "unit"), rows, numeric=(2,))


def _disturbance_rows(problem: Problem, seed: Any) -> list[tuple[str, str, str, str]]:
    """(key, meaning, value, unit) of the problem's disturbances: the road and its
    suspension (eq. 17), the payloads and the seed of the random ones."""
    d = problem.disturbances
    rows: list[tuple[str, str, str, str]] = []
    mu = problem.robot.slip_friction
    if mu > 0.0:
        rows.append(("robot.slip_friction", "wheel slip: |traction_k| <= mu N_k, |lateral| <= mu (N1 + N2)",
                     _fmt(mu), "-"))
    if d is None:
        return rows
    if d.road is not None:
        road, prof = d.road, d.road.profile
        kind = ("bumps" if isinstance(prof, BumpsSpec) else "table" if isinstance(prof, TableSpec)
                else "iso8608" if isinstance(prof, Iso8608Spec) else type(prof).__name__)
        rows += [
            ("disturbances.road.kind", "road profile", kind, ""),
            ("disturbances.road.suspension.stiffness", "suspension stiffness (eq. 17's c, not the motor constant)",
             _fmt(road.stiffness), "N/m"),
            ("disturbances.road.suspension.damping", "suspension damping (eq. 17's alpha)",
             _fmt(road.damping), "N s/m"),
        ]
        if kind == "bumps":
            rows += [
                ("disturbances.road.amplitude.mean", "bump height, mean", _fmt(prof.amplitude_mean), "m"),
                ("disturbances.road.amplitude.std", "bump height, standard deviation", _fmt(prof.amplitude_std), "m"),
                ("disturbances.road.spacing.mean", "bump spacing, mean", _fmt(prof.spacing_mean), "m"),
                ("disturbances.road.spacing.std", "bump spacing, standard deviation", _fmt(prof.spacing_std), "m"),
                ("disturbances.road.width", "length of one bump", _fmt(prof.width), "m"),
                ("disturbances.road.start", "first bump", "one mean spacing" if prof.start is None
                 else _fmt(prof.start), "m"),
                ("disturbances.road.length", "road generated (flat beyond)", _fmt(prof.length), "m"),
            ]
        elif kind == "table":
            rows += [
                ("disturbances.road.s", "table points, from ... to", f"{len(prof.s)} points, "
                 f"{_fmt(prof.s[0])} ... {_fmt(prof.s[-1])}", "m"),
                ("disturbances.road.h", "road height, lowest ... highest",
                 f"{_fmt(min(prof.h))} ... {_fmt(max(prof.h))}", "m"),
            ]
        elif kind == "iso8608":
            rows += [
                ("disturbances.road.class", "ISO 8608 road class", str(prof.road_class), ""),
                ("disturbances.road.wavelength.min", "shortest wavelength", _fmt(prof.wavelength_min), "m"),
                ("disturbances.road.wavelength.max", "longest wavelength", _fmt(prof.wavelength_max), "m"),
                ("disturbances.road.step", "table spacing", _fmt(prof.step), "m"),
                ("disturbances.road.length", "road generated (flat beyond)", _fmt(prof.length), "m"),
            ]
    if d.payload is not None:
        p = d.payload
        rows += [
            ("disturbances.payload.mass", "payload that lands on the platform", _fmt(p.mass), "kg"),
            ("disturbances.payload.time", "when it lands", _fmt(p.time), "s"),
            ("disturbances.payload.position", "where, [x1, y1] from A", _fmt(list(p.position)), "m"),
            ("disturbances.payload.mode", "continuous velocities, or a plastic drop", p.mode, ""),
            ("disturbances.payload.yaw_inertia", "its own yaw inertia", _fmt(p.yaw_inertia), "kg m^2"),
        ]
    if d.moving_payload is not None:
        p = d.moving_payload
        rows += [
            ("disturbances.moving_payload.mass", "payload moving on the platform (rheonomic)", _fmt(p.mass), "kg"),
            ("disturbances.moving_payload.from", "r0, [x1, y1] from A", _fmt(list(p.start_at)), "m"),
            ("disturbances.moving_payload.to", "r1, [x1, y1] from A", _fmt(list(p.end_at)), "m"),
            ("disturbances.moving_payload.period", "period of its path", _fmt(p.period), "s"),
            ("disturbances.moving_payload.yaw_inertia", "its own yaw inertia", _fmt(p.yaw_inertia), "kg m^2"),
        ]
    if d.road is not None and not isinstance(d.road.profile, TableSpec) and seed is not None:
        rows.append(("seed", "seed of the random road this run drew", _fmt(seed), ""))
    return rows


def _disturbance_blocks(problem: Problem, seed: Any) -> list[Block]:
    rows = _disturbance_rows(problem, seed)
    if not rows:
        return [Heading("Disturbances", anchor="disturbances-section"),
                Paragraph("None: a flat road, no payload and rolling without slip.")]
    return [Heading("Disturbances", anchor="disturbances-section"),
            Table("disturbances", ("key", "meaning", "value", "unit"), tuple(rows), numeric=(2,))]


def _schedule_table(problem: Problem) -> Table:
    vs, sim = problem.voltages, problem.simulation
    if vs is None:
        return Table("voltages", ("t [s]", "U1 [V]", "U2 [V]"), (), note="No voltage schedule.")
    hold = getattr(vs, "hold", "zero_order")
    end = sim.duration if sim is not None else math.nan
    rows = []
    for k, (t, u1, u2) in enumerate(zip(vs.times, vs.U1, vs.U2)):
        until = vs.times[k + 1] if k + 1 < len(vs.times) else end
        rows.append((_fmt(t), _fmt(until), _fmt(u1), _fmt(u2)))
    rows_cut, note = _cut(rows, "knots")
    how = ("each row holds from its time until the next (zero-order hold)" if hold == "zero_order"
           else "linear interpolation between the knots, the last value held")
    note = f"Voltages: {how}. U1 drives wheel 1 (right), U2 wheel 2 (left). {note}".strip()
    return Table("voltages", ("from t [s]", "until t [s]", "U1 [V]", "U2 [V]"), rows_cut,
                 numeric=(0, 1, 2, 3), note=note)


def _has_slip(run: RunFolder) -> bool:
    return run.problem.robot.slip_friction > 0.0 or "v_slip_lat" in run.trajectory


RESIDUAL_LABEL = "max constraint residual |A(q) qdot| (eq. 2)"
SLIP_RESIDUAL_LABEL = ("max |A(q) qdot| (eq. 2): with wheel slip, the fastest slip of a contact "
                       "(see Wheel slip), not an error")


def _run_table(run: RunFolder) -> Table:
    s = run.summary
    slip = _has_slip(run)
    items = [
        ("status", s.get("status"), ""),
        ("success", s.get("success"), ""),
        ("complete", s.get("complete"), ""),
        ("message", s.get("message") or "", ""),
        ("steps", s.get("steps"), ""),
        ("dt", s.get("dt"), "s"),
        ("duration", s.get("duration"), "s"),
        ("t_end", s.get("t_end"), "s"),
        ("rows", run.rows or len(run.trajectory["t"]), ""),
        ("seed of the random disturbances", s.get("seed") if run.problem.disturbances is not None else None, ""),
        ("wall time of the stepping", s.get("wall_time_s"), "s"),
        (SLIP_RESIDUAL_LABEL if slip else RESIDUAL_LABEL, s.get("max_constraint_residual"), "m/s"),
    ]
    rows = tuple((k, _fmt(v), u) for k, v, u in items if v is not None and v != "")
    data = tuple({"key": "max_constraint_residual" if k in (RESIDUAL_LABEL, SLIP_RESIDUAL_LABEL) else k}
                 for k, _, _ in rows)
    return Table("run", ("item", "value", "unit"), rows, numeric=(1,), row_data=data)


_CONTACTS = (
    # name, meaning, velocity column, sliding column
    ("long1", "wheel 1 (right): its contact along the heading", "v_slip1", "sliding1"),
    ("long2", "wheel 2 (left): its contact along the heading", "v_slip2", "sliding2"),
    ("lateral", "the axle's contact across the heading (+ left)", "v_slip_lat", "sliding_lat"),
)


def _slip_table(run: RunFolder) -> Table:
    """The contacts' slip with wheel slip: the fastest slip of each and how long it slid."""
    tr = run.trajectory
    t = tr["t"]
    dt = float(run.summary.get("dt") or (t[1] - t[0] if t.size > 1 else 0.0))
    rows, data = [], []
    for name, meaning, vcol, scol in _CONTACTS:
        if vcol not in tr:
            continue
        if vcol in run.stats:  # over every row
            pk = Peak(name, meaning, run.stats[vcol].peak, "m/s", run.stats[vcol].t)
            sliding = run.stats[scol].nonzero * dt if scol in run.stats else math.nan
        else:
            pk = _peak(name, meaning, "m/s", t, tr[vcol])
            sliding = float(np.count_nonzero(tr[scol]) * dt) if scol in tr else math.nan
        rows.append((name, meaning, _fmt(pk.value), _fmt(pk.t), _fmt(sliding)))
        data.append({"key": name, "value": repr(pk.value), "t": repr(pk.t)})
    return Table("slip", ("contact", "meaning", "max |slip velocity| [m/s]", "at t [s]", "time sliding [s]"),
                 tuple(rows), numeric=(2, 3, 4), row_data=tuple(data),
                 note="The slip velocity of a contact is the velocity of the wheel's point on the ground "
                      "(V -+ l Omega - r phi_k' along the heading, the axle's velocity across it); it is "
                      "the row of A(q) qdot (eq. 2) that rolling without slip holds at zero.")


def _state_table(initial: Mapping[str, Any], final: Mapping[str, Any]) -> Table:
    rows = tuple((k, _fmt(initial.get(k)), _fmt(final.get(k)), u) for k, u in _INITIAL)
    return Table("state", ("variable", "initial", "final", "unit"), rows, numeric=(1, 2))


def _peak_table(peaks: Sequence[Peak], note: str = "First time the peak of the absolute value is reached.") -> Table:
    rows = tuple((p.label, _fmt(p.value), p.unit, _fmt(p.t)) for p in peaks)
    data = tuple({"key": p.key, "value": repr(p.value), "t": repr(p.t)} for p in peaks)
    return Table("peaks", ("quantity", "peak", "unit", "at t [s]"), rows, numeric=(1, 3),
                 row_data=data, note=note)


def _energy_table(eb: Mapping[str, Any]) -> Table:
    e_in = eb.get("electrical_in")
    rows, data = [], []
    for key, label, unit in _ENERGY:
        v = eb.get(key)
        share = ""
        if unit == "J" and key != "electrical_in" and isinstance(v, (int, float)) \
                and isinstance(e_in, (int, float)) and e_in != 0:
            share = f"{100.0 * v / e_in:.4g}"
        rows.append((label, _fmt(v), unit, share))
        data.append({"key": key, "value": repr(v)})
    return Table("energy", ("term", "value", "unit", "share of input [%]"), tuple(rows),
                 numeric=(1, 3), row_data=tuple(data))


ELEMENT_NAMES = {
    ("spin", 1): "wheel 1 (right), rolling friction",
    ("spin", 2): "wheel 2 (left), rolling friction",
    ("long", 1): "long1: wheel 1 (right), contact along the heading",
    ("long", 2): "long2: wheel 2 (left), contact along the heading",
    ("lat", 0): "lateral: the axle's contact across the heading",
}
"""How the report names a friction element (``element``, ``wheel`` of an event)."""

EVENT_NAMES = {
    # (element kind, event kind) -> (shown, meaning)
    ("spin", "stick"): ("stick", "the wheel stops and static rolling friction holds it"),
    ("spin", "breakaway"): ("breakaway", "a held wheel starts to turn"),
    ("spin", "reverse"): ("reverse", "the wheel stops and turns the other way"),
    ("spin", "roll"): ("roll on", "the wheel's spin reaches zero and it keeps turning the same way"),
    ("contact", "stick"): ("grip", "a sliding contact stops sliding and static friction holds it"),
    ("contact", "breakaway"): ("slide", "a gripping contact starts to slide (its friction bound is reached)"),
    ("contact", "reverse"): ("slide reverses", "a sliding contact's slip stops and it slides the other way"),
    ("contact", "roll"): ("slide on", "a sliding contact's slip passes zero and it slides on the same way"),
}
"""How the report names a friction event, for the wheels' rolling friction (eq. 16) and for
the contacts of wheel slip."""


def _element_of(event: Mapping[str, Any]) -> str:
    """``spin``, ``long`` or ``lat``: the event's own ``element``, else (a summary written
    before events named their element) ``lat`` for the axle (wheel 0) and ``spin``."""
    element = event.get("element")
    if element in ("spin", "long", "lat"):
        return str(element)
    return "lat" if event.get("wheel") == 0 else "spin"


def _events_table(events: Any) -> Table:
    rows, seen = [], []
    for e in events if isinstance(events, list) else []:
        if not isinstance(e, dict):
            continue
        element = _element_of(e)
        wheel = e.get("wheel")
        contact = ELEMENT_NAMES.get((element, wheel), f"{element} {_fmt(wheel)}")
        group = "spin" if element == "spin" else "contact"
        kind = str(e.get("kind", ""))
        shown, _ = EVENT_NAMES.get((group, kind), (kind, ""))
        rows.append((_fmt(e.get("t")), contact, shown))
        if (group, kind) not in seen:
            seen.append((group, kind))
    rows_cut, note = _cut(rows, "events")
    if not rows:
        note = "No friction events."
    else:
        meaning = "; ".join(f"{EVENT_NAMES[k][0]}: {EVENT_NAMES[k][1]}" for k in EVENT_NAMES if k in seen)
        note = f"{meaning}. {note}".strip() if meaning else note
    return Table("events", ("t [s]", "contact", "event"), rows_cut, numeric=(0,), note=note)


SIMULATE_FIGURES = (
    ("path.png", "Path", "Path of the axle midpoint A, with the heading."),
    ("speeds.png", "Speeds", "Speed V and yaw rate Omega."),
    ("electrical.png", "Currents and voltages", "Motor currents i1, i2 and voltages U1, U2."),
    (ROAD_FIGURE, "Road and body heave",
     "The road height h under the robot against the distance travelled s, and the body's "
     "vertical displacement z against t on its suspension (eq. 17, the seed's Fig. 4a)."),
    (SLIP_FIGURE, "Wheel slip",
     "Slip velocities of the contacts: along the heading at each wheel (long1, long2) and "
     "across it at the axle (lateral, + left); zero while a contact grips."),
    (REACTIONS_FIGURE, "Reactions",
     "Constraint reactions: traction, lateral force (ground on the axle, + left), the "
     "wheels' force R12 and moment M12 on the platform at A (eq. 19), and the rolling "
     "friction moments with the stuck intervals shaded."),
    (GAUSS_FIGURE, "Gauss's Z and eq. 18",
     "Z, the QP objective at its minimum, against Z_eq18 = 1/2 sum R_i^2/m_i from the "
     "constraint forces, and their relative difference."),
    (ANIMATION, "Animation", "Animation of the run."),
)
"""The figures of a simulate page: file, title, caption."""


def build_blocks(run: RunFolder, images: Sequence[str]) -> list[Block]:
    """The content of a simulate page, in order.

    Parameters
    ----------
    run : RunFolder
    images : sequence of str
        The image files present in the run folder (names); only these are shown.
    """
    s, pb = run.summary, run.problem
    derived = s.get("derived") if isinstance(s.get("derived"), dict) else {}
    final = s.get("final_state") if isinstance(s.get("final_state"), dict) else {}
    have = set(images)
    blocks: list[Block] = [
        Heading(f"gaussopt report: {pb.name}", level=1),
        Paragraph(f"Problem file: {s.get('source', pb.source)}. Run folder: {run.path}."),
    ]
    if s.get("complete") is False:
        blocks.append(Paragraph(f"This run did not finish ({s.get('status', 'incomplete')}): it "
                                f"stopped at t = {_fmt(s.get('t_end'))} s of {_fmt(s.get('duration'))} s, "
                                "and everything below covers the rows computed until then."))
    blocks += [
        Heading("Run", anchor="run-section"),
        _run_table(run),
        Heading("Robot parameters", anchor="parameters-section"),
        _parameter_table(pb, derived),
        Heading("Derived quantities", anchor="derived-section"),
        _derived_table(derived),
        *_disturbance_blocks(pb, s.get("seed")),
        Heading("State and voltages", anchor="voltages-section"),
        Heading("Initial and final state", level=3),
        _state_table({k: getattr(pb.initial, k) for k, _ in _INITIAL}, final),
        Heading("Voltage schedule", level=3),
        _schedule_table(pb),
    ]
    blocks += _figure_blocks(SIMULATE_FIGURES, have)
    blocks += [
        Heading("Peak values", anchor="peaks-section"),
        _peak_table(peak_values(run)),
        Heading("Energy balance", anchor="energy-section"),
        _energy_table(_energy_balance(run)),
    ]
    if _has_slip(run):
        blocks += [Heading("Wheel slip", anchor="slip-section"), _slip_table(run)]
    blocks += [
        Heading("Friction events", anchor="events-section"),
        _events_table(s.get("events")),
    ]
    return blocks


def _is_png(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == _PNG_MAGIC
    except OSError:
        return False


Sections = Callable[["RunFolder"], tuple[list["Block"], list[str]]]
"""What a kind of run folder adds to a simulate page: ``sections(run) -> (blocks, the
images they show)``; the blocks go first, after the title (a track folder's tracking)."""


def simulate_page(folder: str | os.PathLike[str], sections: Sections | None = None) -> Page:
    """The page of a simulate folder (:func:`load_run`): draws the reaction figures and any
    missing base, road or slip figure, then :func:`build_blocks`; with ``sections``, their
    blocks first (a folder that is a run and more: ``gaussopt track``'s)."""
    run = load_run(folder)
    path = run.path
    drawn = []
    base = {"path.png": plotting.plot_path, "speeds.png": plotting.plot_speeds,
            "electrical.png": plotting.plot_electrical}
    for name in BASE_FIGURES:
        if not _is_png(path / name):
            drawn.append(base[name](run.trajectory, path / name))
    images = list(BASE_FIGURES)
    extra = ((ROAD_FIGURE, ("s", "h", "z"), plotting.plot_road),
             (SLIP_FIGURE, ("v_slip1", "v_slip2", "v_slip_lat"), plotting.plot_slip))
    for name, needs, draw in extra:
        if all(k in run.trajectory for k in needs):
            if not _is_png(path / name):
                drawn.append(draw(run.trajectory, path / name))
            images.append(name)
    drawn.append(plotting.plot_reactions(run.trajectory, run.reactions, path / REACTIONS_FIGURE))
    drawn.append(plotting.plot_gauss(run.reactions, path / GAUSS_FIGURE))
    images += [REACTIONS_FIGURE, GAUSS_FIGURE]
    if (path / ANIMATION).is_file():
        images.append(ANIMATION)
    blocks = build_blocks(run, images)
    if sections is not None:
        extra, _ = sections(run)
        first = next((k for k, b in enumerate(blocks) if isinstance(b, Heading) and b.level == 2), len(blocks))
        blocks[first:first] = extra
    return Page(tuple(blocks), tuple(drawn))


# ---- optimize folders ---------------------------------------------------------------------

OPTIMIZE_PAGE_FIGURES = (
    ("path.png", "Path against the target",
     "The optimised path of A (collocation) against the target, with the exact simulator's "
     "replay of the optimised voltages (dt = 1 ms) when it succeeded."),
    ("voltages.png", "Voltages", "The optimised voltage knots U1, U2 and the voltage bound."),
    ("currents.png", "Currents", "The motor currents i1, i2 on the collocation grid and the current bound."),
    (LATERAL_FIGURE, "Lateral force and the no-skid limit",
     "The ground's lateral force on the axle at the collocated points, against mu (N1 + N2)."),
    (REACTIONS_FIGURE, "Reactions on the collocation grid",
     "Constraint reactions at the collocation states (reactions.csv): traction, lateral force "
     "(+ left), the wheels' force R12 and moment M12 on the platform at A (eq. 19), and the "
     "rolling friction moments, with the friction sign smoothed as the optimiser has it "
     "(tanh(phi'/eps): no wheel is ever held, so nothing is shaded)."),
    (GAUSS_FIGURE, "Gauss's Z and eq. 18 on the grid",
     "Z at the collocation states against Z_eq18 = 1/2 sum R_i^2/m_i, and their relative difference."),
    (ANIMATION, "Animation", "Animation of the optimised motion."),
)
"""The figures of an optimize page: file, title, caption."""


def _optimize_result_table(s: Mapping[str, Any]) -> Table:
    mm = (lambda v: None if not isinstance(v, (int, float)) else 1e3 * v)  # noqa: E731
    mv = s.get("most_violated_constraint") if isinstance(s.get("most_violated_constraint"), dict) else {}
    where = ""
    if mv.get("group"):
        where = str(mv.get("group"))
        if "component" in mv:
            where += f" of {mv['component']} in interval {mv.get('interval')} (t = {_fmt(mv.get('t_s'))} s)"
    items = [
        ("status", s.get("status"), ""),
        ("IPOPT status", s.get("ipopt_status"), ""),
        ("success", s.get("success"), ""),
        ("complete", s.get("complete"), ""),
        ("iterations (all stages)", s.get("iterations"), ""),
        ("objective", s.get("objective"), "-"),
        *((f"objective term: {k}", v, "-") for k, v in (s.get("objective_terms") or {}).items()),
        ("max tracking error |p - p_ref|", mm(s.get("max_tracking_error_m")), "mm"),
        ("rms tracking error", mm(s.get("rms_tracking_error_m")), "mm"),
        ("replay: largest deviation of the path", mm(s.get("replay_max_deviation_m")), "mm"),
        ("replay: largest deviation of the heading", s.get("replay_max_heading_deviation_rad"), "rad"),
        ("replay success", s.get("replay_success"), ""),
        ("replay message", s.get("replay_message") or "", ""),
        ("max |U|", s.get("max_abs_voltage_V"), "V"),
        ("max |i|", s.get("max_abs_current_A"), "A"),
        ("max |F_lat| at the collocated points", s.get("max_abs_lateral_force_N"), "N"),
        ("electrical energy int (U1 i1 + U2 i2) dt", s.get("electrical_energy_J"), "J"),
        ("max constraint violation (scaled)", s.get("max_constraint_violation"), "-"),
        ("most violated constraint", where, ""),
        ("hint", s.get("hint") or "", ""),
        ("solve time", s.get("solve_time_s"), "s"),
        ("setup time (NLP build)", s.get("setup_time_s"), "s"),
    ]
    rows = tuple((k, _fmt(v), u) for k, v, u in items if v is not None and v != "")
    return Table("result", ("item", "value", "unit"), rows, numeric=(1,),
                 note="The replay runs the optimised voltages in the exact simulator (stick and "
                      "breakaway included) and compares it with the collocation trajectory on its grid.")


def _stages_table(stages: Any) -> Table:
    rows = []
    for k, st in enumerate(stages if isinstance(stages, list) else []):
        if isinstance(st, dict):
            status = str(st.get("status", ""))
            if st.get("ipopt_status") and st.get("ipopt_status") != status:
                status += f" (IPOPT: {st['ipopt_status']})"
            rows.append((str(k + 1), _fmt(st.get("friction_smoothing")), str(st.get("start", "")),
                         status, _fmt(st.get("iterations"))))
    note = ("The friction-sign continuation: a first solve with a wider friction sign tanh(phi'/eps), "
            "then one at the set eps from its solution and multipliers." if len(rows) > 1 else "")
    return Table("stages", ("stage", "eps [rad/s]", "start", "status", "iterations"), tuple(rows),
                 numeric=(1, 4), note=note if rows else "No IPOPT solve recorded.")


def _settings_table(s: Mapping[str, Any]) -> Table:
    items = [
        ("scheme", s.get("scheme"), ""),
        ("degree", s.get("degree"), ""),
        ("intervals N", s.get("intervals"), ""),
        ("duration T", s.get("duration_s"), "s"),
        ("voltage hold", s.get("voltage_hold"), ""),
        ("voltage knots", s.get("voltage_knots"), ""),
        ("voltage bound |U_k|", s.get("voltage_bound_V"), "V"),
        ("current bound |i_k|", s.get("current_bound_A"), "A"),
        ("no-skid limit mu (N1 + N2)", s.get("lateral_force_limit_N"), "N"),
        ("friction smoothing eps", s.get("friction_smoothing_rad_s"), "rad/s"),
    ]
    target = s.get("target") if isinstance(s.get("target"), dict) else {}
    items += [(f"target.{k}", v, "") for k, v in target.items()]
    rows = tuple((k, _fmt(v), u) for k, v, u in items if v is not None and v != "")
    return Table("settings", ("setting", "value", "unit"), rows, numeric=(1,))


def _knots_table(knots: Mapping[str, np.ndarray], hold: str) -> Table:
    rows = [(_fmt(t), _fmt(u1), _fmt(u2)) for t, u1, u2 in zip(knots["t"], knots["U1"], knots["U2"])]
    rows_cut, note = _cut(rows, "knots")
    how = ("linear interpolation between the knots" if hold == "linear"
           else "each knot holds until the next (zero-order hold)")
    return Table("knots", ("t [s]", "U1 [V]", "U2 [V]"), rows_cut, numeric=(0, 1, 2),
                 note=f"voltages.csv, full precision in the file; {how}. {note}".strip())


def optimize_page(folder: str | os.PathLike[str]) -> Page:
    """The page of an optimize folder (``gaussopt optimize --out``): needs
    :data:`OPTIMIZE_FILES`; shows ``reactions.csv`` (the reactions on the collocation
    grid) when present, and draws any missing figure of :data:`OPTIMIZE_FIGURES` and the
    reaction figures from the tables."""
    path = Path(folder)
    if not path.is_dir():
        raise ReportError(f"{path}: not an optimize folder: no such directory")
    _need_files(path, OPTIMIZE_FILES, "optimize")
    spath = path / "summary.json"
    s = _read_json(spath)
    traj = _read_table(path / "trajectory.csv", OPTIMIZE_TRAJECTORY_NEEDS)
    knots = _read_table(path / "voltages.csv", ("t", "U1", "U2"), min_rows=1)
    reac = None
    if (path / "reactions.csv").is_file():
        reac = _read_table(path / "reactions.csv", REACTIONS_NEEDS)
        if len(reac["t"]) != len(traj["t"]):
            raise ReportError(f"{path / 'reactions.csv'}: incomplete: {len(reac['t'])} rows, but "
                              f"trajectory.csv has {len(traj['t'])}")
    problem = _problem_of(s, spath)
    name = str(s.get("name") or (problem.name if problem is not None else path.name))
    hold = str(s.get("voltage_hold", "linear"))

    drawn = []
    figs = {
        "path.png": lambda: plotting.optimization_path_figure(traj),
        "voltages.png": lambda: plotting.voltages_figure(knots, hold, s.get("voltage_bound_V")),
        "currents.png": lambda: plotting.currents_figure(traj, s.get("current_bound_A")),
    }
    for fname in OPTIMIZE_FIGURES:
        if not _is_png(path / fname):
            drawn.append(save_figure(figs[fname](), path / fname, dpi=plotting.DPI))
    images = list(OPTIMIZE_FIGURES)
    if _is_png(path / LATERAL_FIGURE):
        images.append(LATERAL_FIGURE)
    if reac is not None:
        zeros = np.zeros(len(traj["t"]))
        drawn.append(plotting.plot_reactions({"t": traj["t"], "stuck1": zeros, "stuck2": zeros}, reac,
                                             path / REACTIONS_FIGURE))
        drawn.append(plotting.plot_gauss(reac, path / GAUSS_FIGURE))
        images += [REACTIONS_FIGURE, GAUSS_FIGURE]
    if (path / ANIMATION).is_file():
        images.append(ANIMATION)

    blocks: list[Block] = [
        Heading(f"gaussopt report: {name} (voltage optimisation)", level=1),
        Paragraph(f"Problem file: {s.get('source', '')}. Folder: {path}."),
    ]
    if s.get("complete") is False:
        blocks.append(Paragraph(f"This optimisation did not finish ({s.get('status', 'incomplete')}): "
                                "the trajectory, voltages and reactions below are its last iterate, "
                                "which need not meet the constraints."))
    blocks += [
        Heading("Result", anchor="result-section"),
        _optimize_result_table(s),
        Heading("IPOPT stages", anchor="stages-section"),
        _stages_table(s.get("stages")),
        Heading("Settings and target", anchor="settings-section"),
        _settings_table(s),
    ]
    if problem is not None:
        derived = describe(problem)
        blocks += [
            Heading("Robot parameters", anchor="parameters-section"),
            _parameter_table(problem, derived),
            Heading("Derived quantities", anchor="derived-section"),
            _derived_table(derived),
        ]
    blocks += _figure_blocks(OPTIMIZE_PAGE_FIGURES, set(images))
    blocks.append(Heading("Peak values on the collocation grid", anchor="peaks-section"))
    if reac is not None:
        blocks.append(_peak_table(reaction_peaks(reac, traj),
                                  note="At the rows of the collocation grid (reactions.csv); first time "
                                       "the peak of the absolute value is reached."))
    else:
        blocks.append(Paragraph("This folder has no reactions.csv (written by gaussopt optimize "
                                "from this version on): the reactions are not shown."))
    blocks += [Heading("Voltage knots", anchor="knots-section"), _knots_table(knots, hold)]
    return Page(tuple(blocks), tuple(drawn))


# ---- ensemble folders -----------------------------------------------------------------------

_DIST_STATS = ("n", "mean", "std", "sem", "min", "p5", "p25", "p50", "p75", "p95", "max")
"""The statistics of a distribution in ``ensemble.json``, in the order shown (any other
key a distribution has is shown after them)."""


_STATE_UNITS = {"t": "s", "x": "m", "y": "m", "psi": "rad", "V": "m/s", "Omega": "rad/s", "i1": "A", "i2": "A"}
"""Units of the state quantities (for distributions that do not carry theirs)."""


def _distribution_table(anchor: str, dists: Any, what: str) -> Table:
    """One row per quantity of a mapping quantity -> {unit, n, mean, ...}."""
    if not isinstance(dists, dict) or not dists:
        return Table(anchor, (what,), (), note="None recorded.")
    keys: list[str] = []
    for d in dists.values():
        if isinstance(d, dict):
            for k in d:
                if k != "unit" and k not in keys:
                    keys.append(k)
    first_seen = {k: j for j, k in enumerate(keys)}
    keys.sort(key=lambda k: (_DIST_STATS.index(k) if k in _DIST_STATS else len(_DIST_STATS), first_seen[k]))
    rows, data = [], []
    for q, d in dists.items():
        if not isinstance(d, dict):
            continue
        rows.append((str(q), str(d.get("unit", _STATE_UNITS.get(str(q), ""))), *(_fmt(d.get(k)) for k in keys)))
        data.append({"key": str(q), **{k: repr(d.get(k)) for k in keys if isinstance(d.get(k), (int, float))}})
    return Table(anchor, (what, "unit", *keys), tuple(rows), numeric=tuple(range(2, 2 + len(keys))),
                 row_data=tuple(data))


def _ensemble_overview(e: Mapping[str, Any]) -> Table:
    skip = {"name", "source", "realisation_seeds", "failed_runs", "peaks", "final", "problem",
            "run_wall_time_s", "run_cpu_time_s", "kind"}
    rows = []
    for k, v in e.items():
        if k in skip or isinstance(v, (dict, list)):
            continue
        rows.append((k, _fmt(v)))
    return Table("ensemble", ("item", "value"), tuple(rows), numeric=(1,),
                 note=str(e.get("realisation_seeds", "")))


def _runs_table(header: list[str], body: list[list[str]]) -> Table:
    def cell(text: str) -> str:
        for number in (int, float):
            try:
                return _fmt(number(text))
            except ValueError:
                pass
        return text

    rows = [tuple(cell(c) for c in r) for r in body]
    rows_cut, note = _cut(rows, "runs")
    numeric = tuple(j for j, h in enumerate(header) if h != "status")
    return Table("runs", tuple(header), rows_cut, numeric=numeric,
                 note=f"runs.csv: one row per run, in index order. {note}".strip())


def _band_spread_table(bands: Mapping[str, np.ndarray]) -> Table:
    """For each band quantity of ``ensemble.csv`` (a ``<q>_p5`` and ``<q>_p95`` column):
    the widest 5-95 % spread over the runs, and when."""
    rows, data = [], []
    t = bands["t"]
    for col in bands:
        if not col.endswith("_p95"):
            continue
        q = col[: -len("_p95")]
        if f"{q}_p5" not in bands:
            continue
        spread = bands[col] - bands[f"{q}_p5"]
        pk = _peak(q, q, "", t, spread)
        rows.append((q, _fmt(pk.value), _fmt(pk.t)))
        data.append({"key": q, "value": repr(pk.value), "t": repr(pk.t)})
    return Table("bands", ("quantity", "widest 5-95 % spread", "at t [s]"), tuple(rows), numeric=(1, 2),
                 row_data=tuple(data), note="ensemble.csv holds the mean and the percentiles of each "
                 "quantity against t; the units are those of trajectory.csv and reactions.csv.")


def ensemble_page(folder: str | os.PathLike[str]) -> Page:
    """The page of an ensemble folder (``gaussopt simulate --runs N --out``): needs
    ``ensemble.json``; shows ``ensemble.csv`` and ``runs.csv`` when present (an interrupted
    ensemble may lack them) and draws the band and peak figures if they are missing."""
    path = Path(folder)
    if not path.is_dir():
        raise ReportError(f"{path}: not an ensemble folder: no such directory")
    _need_files(path, ENSEMBLE_FILES, "ensemble")
    epath = path / "ensemble.json"
    e = _read_json(epath)
    name = str(e.get("name") or path.name)
    bands = _read_table(path / "ensemble.csv", ("t",), min_rows=1) if (path / "ensemble.csv").is_file() else None
    runs = _read_text_table(path / "runs.csv") if (path / "runs.csv").is_file() else None

    drawn: list[Path] = []
    notes: list[str] = []
    if bands is not None and runs is not None and not all(_is_png(path / f) for f in ENSEMBLE_FIGURES):
        header, body = runs
        ok = [r for r in body if "success" not in header or r[header.index("success")].strip() == "1"]
        peaks = {h[: -len("_peak")]: np.array([float(r[j]) for r in ok])
                 for j, h in enumerate(header) if h.endswith("_peak")}
        try:
            drawn += plotting.plot_ensemble(bands, peaks, path, title=name, runs=len(ok))
        except (KeyError, ValueError) as exc:
            notes.append(f"The ensemble figures could not be drawn from the tables ({_one_line(exc)}).")
    figures = [(f, t, c) for f, t, c in (
        ("ensemble_bands.png", "Bands",
         "The 5-95 % and 25-75 % bands, the median and the mean over the runs against t."),
        ("ensemble_peaks.png", "Peak distributions", "Histograms of the runs' peak reactions."),
    )]
    figures += [(p.name, p.stem.replace("_", " "), "") for p in sorted(path.glob("ensemble_*.png"))
                if p.name not in ENSEMBLE_FIGURES]
    have = {f for f, _, _ in figures if _is_png(path / f)}
    problem = _problem_of(e, epath)

    blocks: list[Block] = [
        Heading(f"gaussopt report: {name} (ensemble)", level=1),
        Paragraph(f"Problem file: {e.get('source', '')}. Folder: {path}."),
    ]
    if e.get("complete") is False:
        blocks.append(Paragraph("This ensemble did not finish: the statistics below are those of the "
                                "runs that had finished when it stopped."))
    blocks += [Heading("Ensemble", anchor="ensemble-section"), _ensemble_overview(e)]
    if problem is not None:
        derived = describe(problem)
        blocks += [
            Heading("Robot parameters", anchor="parameters-section"),
            _parameter_table(problem, derived),
            *_disturbance_blocks(problem, e.get("seed")),
        ]
    blocks += _figure_blocks(figures, have)
    blocks += [Paragraph(n) for n in notes]
    blocks += [
        Heading("Peak distributions", anchor="peaks-section"),
        _distribution_table("peaks", e.get("peaks"), "peak of |quantity|"),
        Heading("Final state", level=3),
        _distribution_table("final", e.get("final"), "final"),
        Heading("Wall and CPU time per run", level=3),
        _distribution_table("times", {k: {"unit": "s", **e[k]} for k in ("run_wall_time_s", "run_cpu_time_s")
                                      if isinstance(e.get(k), dict)}, "time"),
    ]
    if bands is not None:
        blocks += [Heading("Bands", anchor="bands-section"), _band_spread_table(bands)]
    failed = e.get("failed_runs") if isinstance(e.get("failed_runs"), list) else []
    blocks.append(Heading("Failed runs", anchor="failed-section"))
    if failed:
        rows = tuple((_fmt(f.get("run")), _fmt(f.get("seed")), str(f.get("status", "")), _fmt(f.get("t_final")),
                      str(f.get("message", ""))) for f in failed if isinstance(f, dict))
        rows_cut, note = _cut(list(rows), "failed runs")
        blocks.append(Table("failed", ("run", "seed", "status", "t_final [s]", "message"), rows_cut,
                            numeric=(0, 1, 3), note=note))
    else:
        blocks.append(Paragraph("None."))
    blocks.append(Heading("Runs", anchor="runs-section"))
    if runs is not None:
        blocks.append(_runs_table(*runs))
    else:
        blocks.append(Paragraph("This folder has no runs.csv."))
    return Page(tuple(blocks), tuple(drawn))


# ---- HTML ---------------------------------------------------------------------------

NARROW_SCREEN_PX = 640
"""Below this viewport width [CSS px] the page tightens its margins, cells and fonts."""

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif;
       max-width: 980px; margin: 2em auto; padding: 0 1em; color: #1b1b1b; line-height: 1.45; }
h1 { font-size: 1.6em; border-bottom: 2px solid #888; padding-bottom: .2em; }
h2 { font-size: 1.3em; margin-top: 1.8em; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.05em; margin-top: 1.3em; }
nav { font-size: .92em; }
nav a { margin-right: .9em; display: inline-block; }
div.scroll { max-width: 100%; overflow-x: auto; }
table { border-collapse: collapse; margin: .6em 0 1em 0; font-size: .92em; }
th, td { border: 1px solid #c8c8c8; padding: .25em .6em; text-align: left; vertical-align: top; }
td { overflow-wrap: anywhere; }
th { background: #eef0f3; }
tr:nth-child(even) td { background: #fafafa; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; overflow-wrap: normal; }
p.note { font-size: .88em; color: #555; margin-top: -.6em; }
figure { margin: .5em 0 1.5em 0; max-width: 100%; overflow-x: auto; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: .9em; color: #444; }
code { font-family: ui-monospace, Menlo, Consolas, monospace; }
@media (max-width: %(narrow)dpx) {
  body { margin: .8em auto; padding: 0 .5em; }
  h1 { font-size: 1.3em; }
  h2 { font-size: 1.15em; }
  table { font-size: .84em; }
  th, td { padding: .2em .35em; }
}
""".replace("%(narrow)d", str(NARROW_SCREEN_PX))


def image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) [px] of a PNG (its IHDR) or a GIF (its screen descriptor), else None."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(26)
    except OSError:
        return None
    if head[:8] == _PNG_MAGIC and head[12:16] == b"IHDR":
        return struct.unpack(">II", head[16:24])
    if head[:6] in (b"GIF87a", b"GIF89a"):
        return struct.unpack("<HH", head[6:10])
    return None


def _data_uri(path: Path) -> str:
    mime = _MIME[path.suffix.lower()]
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def render_html(blocks: Sequence[Block], folder: Path) -> str:
    """One self-contained HTML page; the images are read from ``folder`` and embedded."""
    esc = html.escape
    title = next((b.text for b in blocks if isinstance(b, Heading) and b.level == 1), "gaussopt report")
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(title)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
    ]
    nav = [b for b in blocks if isinstance(b, Heading) and b.level == 2 and b.anchor]
    for b in blocks:
        if isinstance(b, Heading):
            anchor = f' id="{esc(b.anchor)}"' if b.anchor else ""
            out.append(f"<h{b.level}{anchor}>{esc(b.text)}</h{b.level}>")
            if b.level == 1 and nav:
                links = " ".join(f'<a href="#{esc(h.anchor)}">{esc(h.text)}</a>' for h in nav)
                out.append(f"<nav>{links}</nav>")
        elif isinstance(b, Paragraph):
            out.append(f"<p>{esc(b.text)}</p>")
        elif isinstance(b, Table):
            out.append(f'<div class="scroll"><table id="{esc(b.anchor)}">')
            out.append("<thead><tr>" + "".join(f"<th>{esc(h)}</th>" for h in b.header) + "</tr></thead>")
            out.append("<tbody>")
            for k, row in enumerate(b.rows):
                attrs = ""
                if k < len(b.row_data):
                    attrs = "".join(f' data-{esc(n)}="{esc(v)}"' for n, v in b.row_data[k].items())
                cells = "".join(
                    f'<td class="num">{esc(c)}</td>' if j in b.numeric else f"<td>{esc(c)}</td>"
                    for j, c in enumerate(row)
                )
                out.append(f"<tr{attrs}>{cells}</tr>")
            out.append("</tbody></table></div>")
            if b.note:
                out.append(f'<p class="note">{esc(b.note)}</p>')
        elif isinstance(b, Image):
            size = image_size(folder / b.file)
            style = f' style="min-width: {math.ceil(MIN_IMAGE_SCALE * size[0])}px"' if size else ""
            dims = f' width="{size[0]}" height="{size[1]}"' if size else ""
            out.append("<figure>")
            out.append(f'<img src="{_data_uri(folder / b.file)}" alt="{esc(b.alt)}"{dims}{style}>')
            if b.caption:
                out.append(f"<figcaption>{esc(b.caption)} ({esc(b.file)})</figcaption>")
            out.append("</figure>")
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


# ---- Markdown -----------------------------------------------------------------------


def _md_cell(text: str) -> str:
    return (text.replace("\\", "\\\\").replace("|", "\\|").replace("<", "&lt;")
            .replace("*", "\\*").replace("\n", " "))


def render_markdown(blocks: Sequence[Block]) -> str:
    """The page as Markdown; images are referred to by their relative file names."""
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out += ["#" * b.level + " " + _md_cell(b.text), ""]
        elif isinstance(b, Paragraph):
            out += [_md_cell(b.text), ""]
        elif isinstance(b, Table):
            align = ["---:" if j in b.numeric else "---" for j in range(len(b.header))]
            out.append("| " + " | ".join(_md_cell(h) for h in b.header) + " |")
            out.append("| " + " | ".join(align) + " |")
            out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in b.rows]
            out.append("")
            if b.note:
                out += [f"*{_md_cell(b.note)}*", ""]
        elif isinstance(b, Image):
            out += [f"![{_md_cell(b.alt)}]({b.file})", ""]
            if b.caption:
                out += [_md_cell(b.caption), ""]
    return "\n".join(out).rstrip("\n") + "\n"


# =======================================================================================
# Writing
# =======================================================================================

PageBuilder = Callable[[Path], Page]
"""What makes a folder's page: ``builder(folder) -> Page`` (raises :class:`ReportError`)."""

REPORT_KINDS: dict[str, PageBuilder] = {
    "simulate": simulate_page,
    "optimize": optimize_page,
    "ensemble": ensemble_page,
}
"""The page builder of each kind of folder (:func:`folder_kind`)."""
FOLDER_KINDS = tuple(REPORT_KINDS)


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote."""

    html: Path
    markdown: Path
    figures: tuple[Path, ...]
    """The figures drawn by this call (the reaction figures and any missing one)."""
    images: tuple[Path, ...]
    """Every image shown in the report."""
    wall_time_s: float
    kind: str = "simulate"
    """The kind of folder (:func:`folder_kind`)."""


def write_report(run_dir: str | os.PathLike[str],
                 kinds: Mapping[str, PageBuilder] | None = None) -> Report:
    """Write ``report.html`` and ``report.md`` (and the figures they need) into a folder
    this tool wrote.

    Parameters
    ----------
    run_dir : str or os.PathLike
        A folder written by ``gaussopt simulate``, ``gaussopt optimize`` or
        ``gaussopt simulate --runs`` (or a kind in ``kinds``).
    kinds : mapping, optional
        Page builders of further kinds of folders (or replacements), on top of
        :data:`REPORT_KINDS`.

    Returns
    -------
    Report

    Raises
    ------
    ReportError
        If the folder is missing, of no known kind, incomplete or unreadable.
    """
    t0 = time.perf_counter()
    folder = Path(run_dir)
    kind = folder_kind(folder)
    builders = {**REPORT_KINDS, **(kinds or {})}
    if kind not in builders:
        declared = _declared_kind(folder)
        where = declared[1] if declared is not None else folder
        raise ReportError(f"{where}: kind: expected one of {', '.join(sorted(builders))}, "
                          f"got {kind!r} (no report for that kind of folder in this version)")
    page = builders[kind](folder)
    blocks = list(page.blocks)
    page_html = render_html(blocks, folder)
    md = render_markdown(blocks)
    html_path = atomic_write(folder / HTML_NAME, lambda fh: fh.write(page_html))
    md_path = atomic_write(folder / MARKDOWN_NAME, lambda fh: fh.write(md))
    images = tuple(folder / b.file for b in blocks if isinstance(b, Image))
    return Report(html=html_path, markdown=md_path, figures=tuple(page.figures), images=images,
                  wall_time_s=time.perf_counter() - t0, kind=kind)
