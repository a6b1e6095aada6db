"""Reading back the folders this tool writes: the files of a previous run, as the commands
that take a folder (``--warm-start``, ``report``, ``animate``) need them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .tables import read_csv, read_table_file, table_path

HOLDS = ("linear", "zero_order")
"""Voltage holds of an optimisation's knots (``summary.json``'s ``voltage_hold``)."""


class FolderError(ValueError):
    """A folder (or a file in it) is missing or malformed: the message names the file, on
    one line."""


def read_warm_start(path: str | Path) -> dict[str, Any]:
    """Read a previous ``gaussopt optimize`` output folder (or its ``voltages.csv``) for a
    warm start: ``knots`` (t, U1, U2), ``hold``, and ``trajectory`` if present.

    Raises
    ------
    FolderError
        If the files are missing or malformed.
    """

    p = Path(path)
    folder = p if p.is_dir() else p.parent
    vfile = p if p.is_file() else folder / "voltages.csv"
    try:
        knots = read_csv(vfile)
    except (OSError, ValueError) as exc:
        raise FolderError(f"{vfile}: expected a voltages.csv of a previous run ({exc})") from None
    if not {"t", "U1", "U2"} <= set(knots) or knots["t"].size < 1:
        raise FolderError(f"{vfile}: expected columns t, U1, U2 and at least one row")
    hold = "linear"
    summary = folder / "summary.json"
    if summary.is_file():
        try:
            hold = json.loads(summary.read_text(encoding="utf-8")).get("voltage_hold", "linear")
        except (OSError, ValueError):
            pass
    traj = None
    tfile = table_path(folder, "trajectory")  # .parquet or .csv
    if tfile is not None:
        try:
            traj = read_table_file(tfile)
        except (OSError, ValueError):
            traj = None
    return {"knots": knots, "hold": hold if hold in HOLDS else "linear", "trajectory": traj}
