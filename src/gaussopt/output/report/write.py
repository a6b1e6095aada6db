"""Writing a folder's report: :func:`write_report` finds the folder's kind
(:func:`gaussopt.output.report.folder.folder_kind`) and hands it to that kind's page builder
(:data:`REPORT_KINDS`), then writes ``report.html`` and ``report.md`` atomically.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from ..atomic import atomic_write
from .document import Image, Page, render_html, render_markdown
from .ensemble import ensemble_page
from .folder import HTML_NAME, MARKDOWN_NAME, ReportError, declared_kind, folder_kind
from .identify import identify_page
from .optimize import optimize_page
from .simulate import simulate_page
from .spectra import spectra_blocks
from .track import track_page
from .track_ensemble import track_ensemble_page

PageBuilder = Callable[[Path], Page]
"""What makes a folder's page: ``builder(folder) -> Page`` (raises :class:`ReportError`)."""

REPORT_KINDS: dict[str, PageBuilder] = {
    "simulate": simulate_page,
    "optimize": optimize_page,
    "ensemble": ensemble_page,
    "track": track_page,
    "identify": identify_page,
    "track_ensemble": track_ensemble_page,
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
        A folder written by ``gaussopt simulate``, ``optimize``, ``track``, ``identify``,
        ``simulate --runs`` or ``track --runs`` (or a kind in ``kinds``).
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
        declared = declared_kind(folder)
        where = declared[1] if declared is not None else folder
        raise ReportError(f"{where}: kind: expected one of {', '.join(sorted(builders))}, "
                          f"got {kind!r} (no report for that kind of folder in this version)")
    page = builders[kind](folder)
    blocks = list(page.blocks) + spectra_blocks(folder)
    page_html = render_html(blocks, folder)
    md = render_markdown(blocks)
    html_path = atomic_write(folder / HTML_NAME, lambda fh: fh.write(page_html))
    md_path = atomic_write(folder / MARKDOWN_NAME, lambda fh: fh.write(md))
    images = tuple(folder / b.file for b in blocks if isinstance(b, Image))
    return Report(html=html_path, markdown=md_path, figures=tuple(page.figures), images=images,
                  wall_time_s=time.perf_counter() - t0, kind=kind)
