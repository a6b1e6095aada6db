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
