"""CSV blocks formatted in two halves at once, and streams sealed by their own threads:
the same bytes as the whole-table writer, every cell reading back as its double.

References: Python's float parsing of each cell (bit for bit), and :func:`write_csv` of
the same columns on one thread.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaussopt.output.tables import CSV_SPLIT_ROWS, CsvStream, ParquetStream, read_parquet, write_csv

ROWS = 2 * CSV_SPLIT_ROWS + 37
"""A block this long is formatted in two halves by a background stream."""

SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, -1e-300, 1e300, 1.7976931348623157e308,
           math.inf, -math.inf, math.nan, 0.1, 1e-7, 12.0, 0.30000000000000004, 1e16, 123456789012345680.0]


def _bits(a):
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def _cells_read_back(path, cols):
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(cols)
    for name, k in zip(cols, range(len(cols))):
        got = np.array([float(line.split(",")[k]) for line in lines[1:]])
        want = np.asarray(cols[name], dtype=float)
        same = (_bits(got) == _bits(want)) | (np.isnan(got) & np.isnan(want))
        assert same.all(), (name, np.flatnonzero(~same)[:5])


@settings(max_examples=25, deadline=None)
@given(values=st.lists(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True), min_size=1, max_size=60),
       seed=st.integers(0, 2**32 - 1))
def test_split_csv_block_has_the_bytes_of_the_whole_table(tmp_path_factory, values, seed):
    tmp = tmp_path_factory.mktemp("split")
    rng = np.random.default_rng(seed)
    pool = np.array(values + SPECIAL)
    cols = {"t": np.arange(ROWS) * 1e-3, "a": rng.choice(pool, ROWS), "b": rng.choice(pool, ROWS),
            "flag": rng.integers(0, 2, ROWS)}
    stream = CsvStream(tmp / "s.csv", background=True)
    stream.append(cols)
    stream.append({k: v[:5] for k, v in cols.items()})
    stream.close()
    whole = {k: np.concatenate([v, v[:5]]) for k, v in cols.items()}
    write_csv(tmp / "w.csv", whole)
    assert (tmp / "s.csv").read_bytes() == (tmp / "w.csv").read_bytes()
    _cells_read_back(tmp / "s.csv", whole)


@pytest.mark.parametrize("cls", [CsvStream, ParquetStream])
def test_streams_sealed_at_once_then_closed(tmp_path, cls):
    """Two streams sealed by their threads (end of file, fsync) and then closed give whole
    files; a block after the seal is refused."""
    rng = np.random.default_rng(3)
    cols = {"t": np.arange(ROWS) * 1e-3, "x": rng.standard_normal(ROWS)}
    ext = cls.suffix
    streams = [cls(tmp_path / f"{name}{ext}", background=True) for name in ("a", "b")]
    for s in streams:
        s.append(cols)
    for s in streams:
        s.seal_soon()
        s.seal_soon()  # (twice is harmless)
    with pytest.raises(RuntimeError, match="append after close"):
        streams[0].append(cols)
    for s in streams:
        s.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"a{ext}", f"b{ext}"]
    for name in ("a", "b"):
        if ext == ".csv":
            _cells_read_back(tmp_path / f"{name}.csv", cols)
        else:
            back = read_parquet(tmp_path / f"{name}.parquet")
            np.testing.assert_array_equal(_bits(back["x"]), _bits(cols["x"]))
