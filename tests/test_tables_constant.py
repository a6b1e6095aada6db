"""CSV tables whose constant columns are formatted once, and streams sealed by their own
threads: the same bytes as pyarrow's CSV writer of every cell, each cell reading back as
its double.

References: Python's float parsing of each cell (bit for bit), and pyarrow's CSV writer
given the whole numeric table.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pyarrow as pa
import pyarrow.csv

from gaussopt.output.tables import CsvStream, ParquetStream, arrow_table, read_parquet, write_csv

ROWS = 2085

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


def _pyarrow_bytes(cols):
    """The CSV of ``cols`` as pyarrow's writer gives it, every cell formatted."""
    sink = pa.BufferOutputStream()
    pa.csv.write_csv(arrow_table(cols), sink, pa.csv.WriteOptions(include_header=False))
    return (",".join(cols) + "\n").encode() + sink.getvalue().to_pybytes()


@settings(max_examples=40, deadline=None)
@given(values=st.lists(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True), min_size=1, max_size=60),
       seed=st.integers(0, 2**32 - 1), streamed=st.booleans())
def test_constant_columns_give_the_bytes_of_every_cell_formatted(tmp_path_factory, values, seed, streamed):
    tmp = tmp_path_factory.mktemp("const")
    rng = np.random.default_rng(seed)
    pool = np.array(values + SPECIAL)
    n = int(rng.integers(1, ROWS))
    cols = {"t": np.arange(n) * 1e-3, "a": rng.choice(pool, n), "b": np.full(n, rng.choice(pool)),
            "z": np.full(n, -0.0), "zz": np.where(np.arange(n) % 2 == 0, 0.0, -0.0),
            "c": np.full(n, values[0]), "flag": rng.integers(0, 2, n), "one": np.ones(n, dtype=bool),
            "k": np.full(n, -7, dtype=np.int64)}
    if streamed:
        stream = CsvStream(tmp / "s.csv", background=seed % 2 == 0)
        for a, b in ((0, n // 3), (n // 3, n // 3 + 1), (n // 3 + 1, n)):
            stream.append({k: v[a:b] for k, v in cols.items()})
        stream.close()
    else:
        write_csv(tmp / "s.csv", cols)
    assert (tmp / "s.csv").read_bytes() == _pyarrow_bytes(cols)
    _cells_read_back(tmp / "s.csv", cols)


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
