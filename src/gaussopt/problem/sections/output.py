"""The ``output`` section of a problem file: the format and decimation of a run's tables.
"""

from __future__ import annotations

from ..schema import ABSENT, MAX_STEPS, Choice, Integer, Record
from ..specs import OUTPUT_FORMATS, OutputSpec

OUTPUT = Record({
    "format": Choice(OUTPUT_FORMATS, default="csv", doc="csv (full precision, shortest round-trip) or parquet"),
    "every": Integer(1, int(MAX_STEPS), 1, what=f"an integer K in [1, {MAX_STEPS:g}] (keep every K-th row)",
                     doc="keep every K-th row of the tables (the summary's peaks still come from every step)"),
}, build=lambda v, ctx: OutputSpec(format=v["format"], every=v["every"]), default=ABSENT,
   doc="how a run's tables are written")
