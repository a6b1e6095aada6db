"""The load spectra section of a report: the damage-equivalent loads per reaction and
Wöhler exponent, the cycles counted, the settings, and the spectra's figures, for any
folder that holds ``spectra.csv`` (a run, a tracked run or an identified log with a
``spectra`` section, an ensemble, or ``gaussopt spectra``'s output).

The numbers come from the folder's own record of them: ``summary.json["spectra"]``,
``ensemble.json["spectra"]`` (with the distribution of the runs' DELs) or
``spectra.json``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .document import Block, Heading, Image, Paragraph, Table, fmt

FIGURES = (
    ("spectra_exceedance.png", "Cumulative exceedance of the reactions' rainflow ranges"),
    ("spectra_psd.png", "Power spectral densities of the reactions (Welch)"),
    ("road_psd.png", "The realised road's PSD against its ISO 8608 class band"),
    ("spectra_del.png", "The runs' damage-equivalent loads"),
)
"""The spectra's figures a folder may hold, with their captions."""


def spectra_record(folder: Path) -> dict[str, Any] | None:
    """The folder's ``spectra`` block (from ``summary.json``, ``ensemble.json`` or
    ``spectra.json``), or None if it holds no spectra."""
    if not (folder / "spectra.csv").is_file():
        return None
    for name in ("spectra.json", "summary.json", "ensemble.json"):
        try:
            doc = json.loads((folder / name).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        block = doc.get("spectra") if isinstance(doc, dict) else None
        if isinstance(block, dict) and isinstance(block.get("del"), dict):
            return block
    return None


def _del_table(block: Mapping[str, Any]) -> Table:
    dels = block["del"]
    units = block.get("units") or {}
    keys = list(next(iter(dels.values()), {}))
    rows = tuple((r, units.get(r, ""), fmt(block.get("cycles", {}).get(r)), *(fmt(dels[r].get(m)) for m in keys))
                 for r in dels)
    return Table("spectra-del", ("reaction", "unit", "cycles", *(f"DEL, M = {m}" for m in keys)), rows,
                 numeric=tuple(range(2, 3 + len(keys))))


def _distribution_table(dist: Mapping[str, Any]) -> Table:
    rows = []
    for r, by_m in dist.items():
        for m, d in by_m.items():
            rows.append((r, m, *(fmt(d.get(k)) for k in ("n", "mean", "p5", "p50", "p95", "ci_low", "ci_high"))))
    return Table("spectra-del-distribution", ("reaction", "M", "runs", "mean", "p5", "p50", "p95",
                                               "95 % CI low", "95 % CI high"), tuple(rows), numeric=tuple(range(2, 9)))


def spectra_blocks(folder: str | Path) -> list[Block]:
    """The spectra section of ``folder``'s report (empty without spectra)."""
    folder = Path(folder)
    block = spectra_record(folder)
    if block is None:
        return []
    st = block.get("settings") or {}
    ref = (f"N_ref = {fmt(block.get('reference_cycles_used'))}" if st.get("reference_distance") is None
           else f"N_ref = distance / {fmt(st.get('reference_distance'))} m = {fmt(block.get('reference_cycles_used'))}")
    out: list[Block] = [
        Heading("Load spectra", anchor="spectra-section"),
        Paragraph(f"Rainflow counts (ASTM E1049-85, half cycles as 0.5) of {fmt(block.get('rows'))} rows from "
                  f"t = {fmt(block.get('t_first'))} s to {fmt(block.get('t_last'))} s; damage-equivalent loads "
                  f"DEL = (sum n_i S_i^M / N_ref)^(1/M), {ref}, from the unbinned ranges; "
                  f"{fmt(st.get('bins'))} range bins in spectra.csv and range_mean.csv."),
        _del_table(block),
    ]
    if isinstance(block.get("del_distribution"), dict):
        out += [Heading("Damage-equivalent loads across the runs", level=3),
                Paragraph(f"The table above is the pooled spectrum of {fmt(block.get('runs_pooled'))} runs; "
                          "below, the distribution of the runs' own DELs (runs.csv: del_REACTION_mM)."),
                _distribution_table(block["del_distribution"])]
    out += [Image(name, caption, caption) for name, caption in FIGURES if (folder / name).is_file()]
    return out
