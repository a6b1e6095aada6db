"""``gaussopt spectra FOLDER``: load spectra of the reactions of any folder that holds
``reactions.csv`` or ``reactions.parquet`` (rainflow counts, damage-equivalent loads,
range-mean matrix, PSDs, figures), read in blocks so that a long run is never held whole.

The settings are those of the folder's problem (its ``spectra`` section, from the
``summary.json`` gaussopt wrote) when it has one, else the section's defaults; each flag
overrides its key and is checked as the key is. It writes ``spectra.csv``,
``range_mean.csv``, ``psd.csv``, ``road_psd.csv`` (a run on a road), ``spectra.json``
(``{"spectra": {"del": {REACTION: {"3": ...}}, ...}}``) and the figures into ``--out``,
else into FOLDER, all of them put in place together or none (a re-run replaces the earlier
set whole, keeping it aside); it rewrites no file that gaussopt did not write.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .common import EXIT_FAILURE, EXIT_OK, BadInput, missing_folders, remove_empty_folders

BLOCK_ROWS = 65536
"""Rows per block read from a table."""
CSV_BLOCK_BYTES = 1 << 20
"""Bytes of CSV text parsed per block (larger blocks raised the peak memory several times
their size, through the allocator)."""
SPECTRA_FILES = ("spectra.csv", "range_mean.csv", "psd.csv", "road_psd.csv", "spectra.json",
                 "spectra_exceedance.png", "spectra_psd.png", "road_psd.png")
"""The files the command writes (the figures' names as :mod:`gaussopt.output.figures.spectra`)."""
WHERE = "gaussopt spectra"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "spectra", help="load spectra of a folder's reactions: rainflow counts, DELs, PSDs",
        description="Rainflow-count (ASTM E1049-85) the reactions of a folder that holds reactions.csv or "
                    "reactions.parquet and write their range spectra (spectra.csv), range-mean matrices "
                    "(range_mean.csv), damage-equivalent loads (spectra.json), Welch PSDs (psd.csv) and "
                    "figures. The settings are the folder's spectra section, each flag overriding its key.")
    p.add_argument("folder", metavar="FOLDER", help="a folder with reactions.csv or reactions.parquet")
    p.add_argument("--reactions", default=None,
                   help="comma-separated reactions (reactions.csv columns, R12 = hypot(R12_x, R12_y)); "
                        "default: R12,M12,F_lat,N1,N2 and F_susp on a road, N_casters")
    p.add_argument("--wohler-exponents", default=None, help="comma-separated Wöhler exponents (default: 3,5,10)")
    p.add_argument("--reference-cycles", type=float, default=None, help="N_ref of the DELs (default: 1e6)")
    p.add_argument("--reference-distance", type=float, default=None,
                   help="instead of --reference-cycles: N_ref = distance travelled / D [m]")
    p.add_argument("--bins", type=int, default=None, help="range bins (default: 64)")
    p.add_argument("--from", dest="start", type=float, default=None,
                   help="start time [s]: rows before it are left out (default: 0)")
    p.add_argument("--out", default=None, help="output folder (default: FOLDER)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(handler=run)


def _list(text: str) -> list[Any]:
    items = [t.strip() for t in text.split(",")]
    return [] if items == [""] else items


def _numbers(text: str, flag: str) -> list[float]:
    out = []
    for item in _list(text):
        try:
            out.append(float(item))
        except ValueError:
            raise BadInput(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    return out


def settings(args, base) -> Any:
    """The :class:`gaussopt.problem.specs.SpectraSpec` of the command: ``base`` (the
    folder's section, or None: the defaults) with each given flag checked as its key."""
    from dataclasses import replace

    from ..problem.sections.spectra import SPECTRA
    from ..problem.specs import SpectraSpec

    spec = base if base is not None else SpectraSpec()
    f = SPECTRA.fields
    if args.reactions is not None:
        spec = replace(spec, reactions=f["reactions"].parse(_list(args.reactions), WHERE, "--reactions"))
    if args.wohler_exponents is not None:
        values = _numbers(args.wohler_exponents, "--wohler-exponents")
        spec = replace(spec, wohler_exponents=f["wohler_exponents"].parse(values, WHERE, "--wohler-exponents"))
    if args.reference_cycles is not None and args.reference_distance is not None:
        raise BadInput("--reference-distance: expected either --reference-cycles or --reference-distance, not both")
    if args.reference_cycles is not None:
        n = f["reference_cycles"].parse(args.reference_cycles, WHERE, "--reference-cycles")
        spec = replace(spec, reference_cycles=n, reference_distance=None)
    if args.reference_distance is not None:
        d = f["reference_distance"].parse(args.reference_distance, WHERE, "--reference-distance")
        spec = replace(spec, reference_cycles=None, reference_distance=d)
    if args.bins is not None:
        spec = replace(spec, bins=f["bins"].parse(args.bins, WHERE, "--bins"))
    if args.start is not None:
        spec = replace(spec, start=f["from"].parse(args.start, WHERE, "--from"))
    return spec


def folder_problem(folder: Path) -> Any:
    """The problem of a folder gaussopt wrote (from its ``summary.json``), or None."""
    from ..problem import ProblemError, parse_problem

    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        return parse_problem(summary["problem"], str(summary.get("source") or folder / "summary.json"))
    except (OSError, ValueError, KeyError, TypeError, ProblemError):
        return None


def _columns(path: Path) -> list[str]:
    from ..output.tables import table_column_names

    try:
        return table_column_names(path)
    except ValueError as err:
        raise BadInput(str(err)) from None


def _blocks(path: Path, columns: Sequence[str]) -> Iterator[dict[str, np.ndarray]]:
    from ..output.tables import table_blocks

    try:
        yield from table_blocks(path, columns, BLOCK_ROWS, CSV_BLOCK_BYTES)
    except ValueError as err:
        raise BadInput(str(err)) from None


def _trajectory(folder: Path, spec, road) -> tuple[float | None, dict[str, np.ndarray] | None, str | None]:
    """(distance travelled from ``from`` on, road PSD columns, road class) from the
    folder's trajectory table, read in blocks."""
    from ..fatigue import RoadProfile, Travelled, road_class, road_psd_columns, road_step
    from ..output.tables import table_path

    path = table_path(folder, "trajectory")
    want_distance = spec.reference_distance is not None
    if path is None or (not want_distance and road is None):
        if want_distance:
            raise BadInput(f"{folder}: --reference-distance needs trajectory.csv (t, V), and there is none")
        return None, None, None
    have = _columns(path)
    cols = [c for c in ("t", "V", "s", "h") if c in have]
    travelled = Travelled(spec.start) if want_distance and {"t", "V"} <= set(cols) else None
    profile = RoadProfile(road_step(road)) if road is not None and {"s", "h"} <= set(cols) else None
    if want_distance and travelled is None:
        raise BadInput(f"{path}: missing columns t, V (needed by --reference-distance)")
    for block in _blocks(path, cols):
        if travelled is not None:
            travelled.feed(block["t"], block["V"])
        if profile is not None:
            profile.feed(block["s"], block["h"])
    klass = road_class(road)
    road_cols = road_psd_columns(*profile.result(), klass) if profile is not None else None
    return (travelled.distance if travelled else None), road_cols, klass


def _check_targets(out: Path) -> None:
    """Refuse to rewrite a file of the command's that gaussopt did not write: in a folder
    without ``spectra.json`` or ``summary.json``, an existing file of that name."""
    if (out / "spectra.json").is_file() or (out / "summary.json").is_file():
        return
    for name in SPECTRA_FILES:
        if (out / name).exists():
            raise BadInput(f"{out / name}: exists and was not written by gaussopt (choose another --out)")


def _output(args, folder: Path) -> tuple[Path, list[Path]]:
    """The folder the spectra go into (FOLDER itself without ``--out``) and the folders
    made for it, checked before the work: it can be written, and a ``--out`` is a folder
    of its own, neither FOLDER's nor one that holds it."""
    from ..output.atomic import OutputError, prepare_output_dir
    from ..output.transaction import ResultFolder

    out = Path(args.out) if args.out is not None else folder
    if out != folder and out.resolve() == folder.resolve():
        out = folder
    if out != folder and out.resolve() in folder.resolve().parents:
        raise BadInput(f"--out {out}: holds {folder}, the folder being read (give --out a folder of its own)")
    made = missing_folders(out)
    try:
        prepare_output_dir(out)
        if out != folder:
            ResultFolder(out)  # not the current folder or one that holds it
    except OutputError as exc:
        remove_empty_folders(made)
        raise BadInput(f"--out {exc}" if out != folder else str(exc)) from None
    try:
        _check_targets(out)
    except BadInput:
        remove_empty_folders(made)
        raise
    return out, made


def _write(out: Path, own: bool, result, summary, road_cols, klass) -> str | None:
    """Write the spectra's files whole or not at all: into a folder of their own (``own``,
    a ``--out``) as a :class:`~gaussopt.output.transaction.ResultFolder` (an earlier
    result there is moved aside whole), else into the folder that holds the reactions as
    a :class:`~gaussopt.output.transaction.FileSet` (the earlier spectra files are moved
    into ``spectra.previous-<stamp>/``, the folder's other files are left alone). A
    signal or a failure before they are in place leaves nothing. Returns the note of
    where an earlier result went, or None.

    Raises
    ------
    OutputError
        A file could not be written or put in place (it names where the file was to go).
    """
    from ..output.atomic import OutputError
    from ..output.figures.spectra import write_spectra
    from ..output.transaction import FileSet, ResultFolder
    from ..runtime.signals import signals_deferred

    def files(where: Path) -> None:
        write_spectra(where, result.tables(), {"spectra": summary}, result.exceedance_columns(), summary["units"],
                      road_cols, klass)

    if not own:
        with FileSet(out, "spectra", SPECTRA_FILES, "spectra.json") as fileset:
            try:
                files(fileset.path)
            except OSError as exc:
                raise OutputError(fileset.rename_in(str(exc))) from None
            fileset.commit()  # and so a signal from now on is ignored
        return fileset.note
    with ResultFolder(out) as folder:
        try:
            files(folder.path)
        except BaseException as exc:
            folder.discard()
            if isinstance(exc, OSError):
                raise OutputError(folder.rename_in(str(exc))) from None
            raise
        with signals_deferred():  # the renames are not cut halfway
            folder.settle(True)  # and so a signal from now on is ignored
    return folder.note


def compute(spec, reactions: Sequence[str], table: Path, weight: float | None = None):
    """The :class:`gaussopt.fatigue.LoadSpectra` of the reactions, fed every row of
    ``table`` in blocks (:meth:`~gaussopt.fatigue.LoadSpectra.finish` gives the results);
    with the robot's ``weight`` [N], gated at rounding as a run gates them
    (:func:`gaussopt.fatigue.rounding_gates`)."""
    from ..fatigue import LoadSpectra, rounding_gates, source_columns

    gates = rounding_gates(weight, reactions) if weight is not None else None
    acc = LoadSpectra(spec, reactions, gates=gates)
    for block in _blocks(table, ("t",) + source_columns(reactions)):
        acc.feed(block)
    return acc


def run(args) -> int:
    from ..fatigue import SpectraError, missing_columns
    from ..output.atomic import OutputError
    from ..output.tables import table_path

    t0 = time.perf_counter()
    folder = Path(args.folder)
    if not folder.is_dir():
        raise BadInput(f"{folder}: expected a folder, got {'a file' if folder.exists() else 'no such folder'}")
    table = table_path(folder, "reactions")
    if table is None:
        raise BadInput(f"{folder}: no reactions.csv or reactions.parquet")
    problem = folder_problem(folder)
    spec = settings(args, problem.spectra if problem is not None else None)
    have = _columns(table)
    road = problem.disturbances.road if problem is not None and problem.disturbances is not None else None
    reactions = spec.reactions_for(road is not None or "F_susp" in have, have)
    lack = missing_columns(reactions, have)
    if lack:
        raise BadInput(f"{table}: missing columns {', '.join(lack)} (for the reactions {', '.join(reactions)})")
    out, made = _output(args, folder)
    try:
        acc = compute(spec, reactions, table, sum(problem.robot.static_loads()) if problem is not None else None)
        distance, road_cols, klass = _trajectory(folder, spec, road)
        result = acc.finish(distance)
    except SpectraError as exc:
        text = str(exc)
        for key, flag, given in (("spectra.from", "--from", args.start),
                                 ("spectra.reference_distance", "--reference-distance", args.reference_distance)):
            if given is not None:
                text = text.replace(key, flag)
        raise BadInput(text) from None
    except (MemoryError, RuntimeError, FloatingPointError) as exc:
        print(f"gaussopt: spectra of {folder}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    summary = result.summary()
    try:
        note = _write(out, out != folder, result, summary, road_cols, klass)
    except OutputError as exc:
        remove_empty_folders(made)
        print(f"gaussopt: {exc}; nothing was put in place", file=sys.stderr)
        return EXIT_FAILURE
    except BaseException:
        remove_empty_folders(made)
        raise
    if note is not None:
        print(f"gaussopt: note: {note}", file=sys.stderr)
    if not args.quiet:
        print(f"spectra: {result.rows} rows of {table.name} from t = {result.t_first:g} s, "
              f"{', '.join(reactions)} -> {out} ({time.perf_counter() - t0:.2f} s)")
    return EXIT_OK
