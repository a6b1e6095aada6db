"""Streams in the background make their rows durable as they go: an fsync of the rows
written so far after each block (in a thread of its own), and the last one before the
rename; a failing fsync, early or last, loses the table and names it.

References: the operating system's own counts (``os.fstat`` of the descriptor that each
fsync is given, against the file's size at that moment), and the bytes of the blocks
appended.
"""

from __future__ import annotations

import errno
import os
import threading

import numpy as np
import pytest

from gaussopt.output import tables
from gaussopt.output.atomic import OutputError
from gaussopt.output.tables import CsvStream, ParquetStream, read_table_file

BLOCK = 3000


def _block(k: int) -> dict:
    t = (np.arange(BLOCK) + k * BLOCK) * 1e-3
    return {"t": t, "x": np.sin(t), "y": np.cos(3 * t)}


@pytest.mark.parametrize("cls", [CsvStream, ParquetStream])
def test_rows_are_made_durable_while_later_blocks_are_written(tmp_path, monkeypatch, cls):
    real = os.fsync
    seen = []  # (thread name, size of the file when its fsync started)

    def fsync(fd):
        seen.append((threading.current_thread().name, os.fstat(fd).st_size))
        return real(fd)

    monkeypatch.setattr(tables.os, "fsync", fsync)
    path = tmp_path / f"run{cls.suffix}"
    stream = cls(path, background=True)
    for k in range(6):
        stream.append(_block(k))
    stream.close()
    early = [size for name, size in seen[:-1]]
    assert seen and all(name.startswith("sync-") for name, _ in seen[:-1]), seen
    assert early and all(size > 0 for size in early), seen  # rows were on their way before the end
    assert seen[-1][1] == path.stat().st_size  # the last fsync saw the whole file
    back = read_table_file(path)
    want = np.concatenate([_block(k)["x"] for k in range(6)])
    np.testing.assert_array_equal(np.asarray(back["x"], dtype=float), want)


@pytest.mark.parametrize("cls", [CsvStream, ParquetStream])
@pytest.mark.parametrize("which", ["early", "last"])
def test_a_failing_fsync_loses_the_table_and_names_it(tmp_path, monkeypatch, cls, which):
    real = os.fsync
    calls = []

    def fsync(fd):
        early = threading.current_thread().name.startswith("sync-")
        calls.append(early)
        if which == "early" and calls.count(True) == 1 or which == "last" and not early:  # the first early one
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd)

    monkeypatch.setattr(tables.os, "fsync", fsync)
    path = tmp_path / f"run{cls.suffix}"
    stream = cls(path, background=True)
    with pytest.raises(OutputError, match=f"{path.name}: cannot write it \\(No space left on device\\)"):
        for k in range(4):
            stream.append(_block(k))
        stream.close()
    stream.discard()
    assert (True in calls) and list(tmp_path.iterdir()) == []
    assert not [t for t in threading.enumerate() if t.name.startswith(("sync-", "write-"))]


@pytest.mark.parametrize("pool", ["shared", "none"])
def test_csv_blocks_formatted_side_by_side_are_the_bytes_of_one_table(tmp_path, monkeypatch, pool):
    """Two streams in the background, their blocks formatted by the shared pool (or, with
    one CPU, each in its stream's thread): the files are byte for byte what pyarrow's CSV
    writer makes of the whole table at once, and every cell reads back as its double."""
    if pool == "none":
        monkeypatch.setattr(tables, "_FORMAT_POOL", [None, os.getpid()])
    rng = np.random.default_rng(11)
    special = np.array([0.0, -0.0, 5e-324, -2.2250738585072014e-308, 1e300, np.inf, -np.inf, np.nan, 0.1, 1e-7])
    blocks = []
    for k in range(7):
        n = 1500 + 37 * k
        x = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
        x[: len(special)] = special
        blocks.append({"t": np.arange(n) * 1e-3 + k, "x": x, "flag": (rng.random(n) < 0.5), "zero": np.zeros(n)})
    streams = [CsvStream(tmp_path / f"{name}.csv", background=True) for name in ("a", "b")]
    for block in blocks:
        for s in streams:
            s.append(block)
    for s in streams:
        s.close()
    whole = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    tables.write_csv(tmp_path / "ref.csv", whole)
    ref = (tmp_path / "ref.csv").read_bytes()
    assert (tmp_path / "a.csv").read_bytes() == ref and (tmp_path / "b.csv").read_bytes() == ref
    back = [line.split(",")[1] for line in ref.decode().splitlines()[1:]]
    got = np.array([float(v) for v in back])
    same = (got.view(np.uint64) == whole["x"].view(np.uint64)) | (np.isnan(got) & np.isnan(whole["x"]))
    assert same.all()


def test_a_block_that_cannot_be_formatted_fails_its_stream_only(tmp_path, monkeypatch):
    real = tables._csv_text

    def failing(names, arrays, *spare):
        if len(arrays[0]) == 999:
            raise OSError(errno.ENOMEM, os.strerror(errno.ENOMEM))
        return real(names, arrays, *spare)

    monkeypatch.setattr(tables, "_csv_text", failing)
    bad, good = CsvStream(tmp_path / "bad.csv", background=True), CsvStream(tmp_path / "good.csv", background=True)
    good.append(_block(0))
    with pytest.raises(OutputError, match="bad.csv: cannot write it"):
        bad.append(_block(0))
        bad.append({k: v[:999] for k, v in _block(1).items()})
        bad.close()
    bad.discard()
    good.append(_block(1))
    good.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.csv"]
    assert len((tmp_path / "good.csv").read_text().splitlines()) == 2 * BLOCK + 1


def test_a_csv_stream_reuses_the_buffers_of_its_written_blocks(tmp_path, monkeypatch):
    """Twenty equal blocks through the shared formatting threads: the stream's text buffers
    are given back once written and taken again, so it allocates a few, not one a block;
    the file is the same bytes as one table written at once."""
    import pyarrow as pa

    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=tables.FORMAT_THREADS)  # (the shared pool, whatever the CPUs)
    monkeypatch.setattr(tables, "_FORMAT_POOL", [pool, os.getpid()])
    made = []
    real = pa.allocate_buffer

    def allocate(size, *args, **kwargs):
        made.append(size)
        return real(size, *args, **kwargs)

    monkeypatch.setattr(pa, "allocate_buffer", allocate)
    stream = CsvStream(tmp_path / "r.csv", background=True)
    blocks = [_block(k) for k in range(20)]
    for block in blocks:
        stream.append(block)
    stream.close()
    pool.shutdown()
    assert 1 <= len(made) <= tables.MAX_PENDING_BLOCKS + tables.FORMAT_THREADS + 1, made
    tables.write_csv(tmp_path / "ref.csv", {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]})
    assert (tmp_path / "r.csv").read_bytes() == (tmp_path / "ref.csv").read_bytes()


@pytest.mark.parametrize("cell_bytes", [None, 4])
def test_the_longest_cells_fit_their_block_buffer(tmp_path, monkeypatch, cell_bytes):
    """Blocks of the longest texts pyarrow writes for a double (a negative number just
    above 1e-6, written without an exponent: 25 characters) through the shared formatting
    threads: the same bytes as the whole table written at once; and with a buffer sized too
    small (``CELL_BYTES`` of 4), the block is formatted into a buffer that grows, with the
    same bytes."""
    import pyarrow as pa

    if cell_bytes is not None:
        monkeypatch.setattr(tables, "CELL_BYTES", cell_bytes)
    grown = []
    real_stream = pa.BufferOutputStream
    monkeypatch.setattr(pa, "BufferOutputStream", lambda *a: grown.append(1) or real_stream(*a))
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=tables.FORMAT_THREADS)
    monkeypatch.setattr(tables, "_FORMAT_POOL", [pool, os.getpid()])
    rng = np.random.default_rng(5)
    blocks = []
    for k in range(3):
        cols = {f"c{j}": -(1.0 + rng.random(2000) * 8.0) * 1e-6 for j in range(6)}
        blocks.append(cols)
    longest = max(len(repr(v)) for v in blocks[0]["c0"])
    stream = CsvStream(tmp_path / "r.csv", background=True)
    for block in blocks:
        stream.append(block)
    stream.close()
    pool.shutdown()
    tables.write_csv(tmp_path / "ref.csv", {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]})
    ref = (tmp_path / "ref.csv").read_bytes()
    assert (tmp_path / "r.csv").read_bytes() == ref
    widest = max(len(cell) for line in ref.decode().splitlines()[1:] for cell in line.split(","))
    assert widest == 25 and longest >= 21, (widest, longest)
    assert (len(grown) == 0) == (cell_bytes is None)  # the sized buffer held them; the small one did not
