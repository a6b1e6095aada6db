"""The report of a folder this tool wrote: one self-contained HTML page and a Markdown twin.

``write_report(folder)`` finds what kind of folder it is (``summary.json``'s ``kind``,
else inferred from the files) and hands it to that kind's page builder; the page is built
once as blocks and rendered twice. One module per job:

- :mod:`.document`: the blocks and their HTML and Markdown renderings;
- :mod:`.folder`: reading folders back (:func:`folder_kind`, :func:`load_run`, tables read
  in blocks), :class:`ReportError`;
- :mod:`.tables`: the tables several pages show (parameters, disturbances, peaks);
- :mod:`.simulate`, :mod:`.optimize`, :mod:`.ensemble`, :mod:`.track`, :mod:`.identify`,
  :mod:`.track_ensemble`: one page per kind of folder;
- :mod:`.write`: :data:`REPORT_KINDS` and :func:`write_report`.

A new kind of folder gets a module with its ``<kind>_page(folder) -> Page`` and an entry in
:data:`REPORT_KINDS`.
"""

from .document import (
    Block,
    Heading,
    Image,
    Page,
    Paragraph,
    Table,
    render_html,
    render_markdown,
)
from .folder import ReportError, RunFolder, folder_kind, load_run, scan_table
from .simulate import build_blocks, simulate_page
from .tables import Peak, peak_values
from .write import FOLDER_KINDS, REPORT_KINDS, Report, write_report

__all__ = [
    "FOLDER_KINDS", "REPORT_KINDS", "Block", "Heading", "Image", "Page", "Paragraph", "Peak", "Report",
    "ReportError", "RunFolder", "Table", "build_blocks", "folder_kind", "load_run", "peak_values",
    "render_html", "render_markdown", "scan_table", "simulate_page", "write_report",
]
