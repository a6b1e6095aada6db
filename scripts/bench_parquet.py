#!/usr/bin/env python
"""Parquet writing of a run's tables: time and size per compression, with and without
dictionary encoding of the float columns.

The tables are those of a 60 s run of the seed robot at dt = 1 ms (60,001 rows of the
trajectory's 16 and the reactions' 46 columns), made by ``gaussopt simulate`` into a
temporary folder, then written whole by ``pyarrow.parquet.write_table`` with each
setting; best of ``--repeats``.

    python scripts/bench_parquet.py               # 7 repeats
    python scripts/bench_parquet.py --repeats 3
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")

import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
import yaml  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_simulate import problem_tree  # noqa: E402

from gaussopt.cli import main as cli  # noqa: E402
from gaussopt.output.tables import arrow_table, read_table  # noqa: E402

SETTINGS = (("snappy", None), ("zstd", 1), ("zstd", 3), ("lz4", None), ("none", None))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="gaussopt-bench-parquet-") as tmp:
        tmp = Path(tmp)
        problem = tmp / "bench.yaml"
        problem.write_text(yaml.safe_dump(problem_tree(60.0), sort_keys=False), encoding="utf-8")
        if cli(["simulate", str(problem), "--no-plots", "--quiet", "--out", str(tmp / "run")]) != 0:
            return 1
        tables = {n: arrow_table(read_table(tmp / "run", n)) for n in ("trajectory", "reactions")}
        print("| compression | float columns | write [ms] | size [MB] |")
        print("| --- | --- | ---: | ---: |")
        for comp, level in SETTINGS:
            for plain in (True, False):
                times, size = [], 0
                for _ in range(args.repeats):
                    t0, size = time.perf_counter(), 0
                    for name, table in tables.items():
                        floats = {f.name for f in table.schema if pa.types.is_floating(f.type)}
                        dictionary = [c for c in table.column_names if c not in floats] if plain else True
                        path = tmp / f"{name}.parquet"
                        pq.write_table(table, path, compression=comp, compression_level=level,
                                       use_dictionary=dictionary)
                        size += path.stat().st_size
                    times.append(time.perf_counter() - t0)
                label = comp + (f" (level {level})" if level is not None else "")
                print(f"| {label} | {'plain' if plain else 'dictionary'} | {min(times) * 1e3:.1f} | "
                      f"{size / 1e6:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
