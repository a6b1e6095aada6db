"""A CSV stream, in the background or not, writes the bytes of pyarrow's CSV writer given
the whole table (blocks of any size, columns constant in part of a block).

Reference: the header line, then ``pyarrow.csv.write_csv`` of the concatenated blocks' rows,
and Python's float parsing of each cell.
"""

from __future__ import annotations

import numpy as np
import pytest

import pyarrow as pa
import pyarrow.csv

from gaussopt.output.tables import CsvStream, arrow_table


def _block(rows: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=rows) * 10.0 ** rng.integers(-9, 9, size=rows)
    half = np.where(np.arange(rows) < rows // 2, 0.0, 1.5)  # constant in each half, not in the block
    return {"t": np.arange(rows) * 1e-3 + seed, "x": x, "zero": np.zeros(rows), "half": half,
            "stuck": rng.random(rows) < 0.5}


def _reference(blocks: list[dict[str, np.ndarray]]) -> bytes:
    whole = {name: np.concatenate([b[name] for b in blocks]) for name in blocks[0]}
    out = pa.BufferOutputStream()
    pyarrow.csv.write_csv(arrow_table(whole), out, pyarrow.csv.WriteOptions(include_header=False))
    return (",".join(whole) + "\n").encode() + out.getvalue().to_pybytes()


@pytest.mark.parametrize("rows", [1, 4095, 8192, 8193])
def test_a_background_csv_stream_writes_the_bytes_of_the_whole_table(tmp_path, rows):
    blocks = [_block(rows, k) for k in range(3)] + [_block(17, 9)]
    stream = CsvStream(tmp_path / "t.csv", background=True)
    for block in blocks:
        stream.append(block)
    stream.close()
    got = (tmp_path / "t.csv").read_bytes()
    assert got == _reference(blocks)
    lines = got.decode().splitlines()
    want = np.concatenate([b["x"] for b in blocks])
    cells = np.array([float(line.split(",")[1]) for line in lines[1:]])
    assert (cells.view(np.uint64) == want.view(np.uint64)).all()


def test_the_background_stream_and_the_plain_one_agree(tmp_path):
    blocks = [_block(8192, k) for k in range(2)]
    for name, background in (("background.csv", True), ("plain.csv", False)):
        stream = CsvStream(tmp_path / name, background=background)
        for block in blocks:
            stream.append(block)
        stream.close()
    assert (tmp_path / "background.csv").read_bytes() == (tmp_path / "plain.csv").read_bytes()
