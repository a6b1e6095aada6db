"""Tables: a mapping of column names to 1-D arrays of one length, written atomically as
CSV (:func:`write_csv`, :class:`CsvStream`) or Parquet (:func:`write_parquet`,
:class:`ParquetStream`), whole or in blocks, and read back by :func:`read_table` in either
format.

Both formats are written by pyarrow's compiled writers: CSV text (floats in the shortest
form that reads back as the same double) or Parquet (binary, columnar, compressed). Python
never formats a cell: pyarrow converts a whole block in C++ with the GIL released, so a
stream can write in a background thread while the run computes the next block. The files
are written as :mod:`gaussopt.output.atomic` writes every file: whole or not at all.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import OutputError, atomic_path, process_umask, write_error
from .table_text import (  # noqa: F401  (named here too: the writers of small tables)
    FLOAT_FORMAT, cell, text_table, write_columns, write_rows, write_text_table,
)

__all__ = [
    "ADDRESS_SPACE_FOR_THREADS",
    "FLOAT_FORMAT",
    "MAX_PENDING_BLOCKS",
    "PARQUET_COMPRESSION",
    "TABLE_FORMATS",
    "CsvStream",
    "ParquetStream",
    "TableStream",
    "arrow_table",
    "import_writers",
    "read_csv",
    "read_parquet",
    "read_table",
    "read_table_file",
    "table_path",
    "table_stream",
    "text_table",
    "threads_allowed",
    "write_csv",
    "write_parquet",
    "write_text_table",
]

TABLE_FORMATS = ("csv", "parquet")
"""Formats of the run tables: ``csv`` (text, the default) and ``parquet`` (columnar binary;
the same columns, typed: float64, and int64 for the integer and flag columns)."""

PARQUET_COMPRESSION = "snappy"
"""Compression of the Parquet column chunks: snappy, which every Parquet reader supports.
Written whole, the tables of a 60 s run (60,001 rows of 16 and 46 columns, float columns
plain) take 83 ms and 20.7 MB with snappy, 161 ms and 12.5 MB with zstd (level 1), 113 ms
and 17.5 MB with lz4, 68 ms and 29.8 MB uncompressed (``scripts/bench_parquet.py``):
snappy is the fastest compression, and costs less time than its saved bytes take to write."""

MAX_PENDING_BLOCKS = 2
"""A stream writing in the background holds at most this many blocks that are not yet on
disk (then :meth:`TableStream.append` waits), so memory stays flat however long the run."""

_BAD_NAME = re.compile(r'[,"\r\n]')


def _pyarrow():
    """pyarrow and its CSV module (imported when a table is first written or read:
    ``import gaussopt`` does not pay for them; :func:`_parquet` adds the Parquet module).

    Unless the environment chose one (``ARROW_DEFAULT_MEMORY_POOL``), pyarrow then uses the
    system allocator: its default (mimalloc) reserves about 1 GB of address space more,
    which under a limit of the address space (``ulimit -v``) makes a run abort in it."""
    if "pyarrow" not in sys.modules:
        os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
    import pyarrow
    import pyarrow.csv

    return pyarrow


def _parquet():
    """pyarrow with its Parquet module (a tenth of a second more to import: only for
    Parquet tables)."""
    pa = _pyarrow()
    import pyarrow.parquet  # noqa: F401  (loads the submodule onto pa)

    return pa


def _parquet_writer(path: Path, schema: Any) -> Any:
    """A Parquet writer of ``schema`` onto the file ``path`` (``pyarrow.parquet``'s public
    writer, its default settings), with :data:`PARQUET_COMPRESSION` and float columns
    plain (:func:`_dictionary_columns`)."""
    return _parquet().parquet.ParquetWriter(str(path), schema, compression=PARQUET_COMPRESSION,
                                            use_dictionary=_dictionary_columns(schema))


def _write_parquet_block(writer: Any, schema: Any, table: Any) -> None:
    """One row group of ``table`` (its schema must be ``schema``) through ``writer``."""
    if not table.schema.equals(schema, check_metadata=False):
        raise ValueError(f"Parquet table: expected the schema of the first block, got\n{table.schema}\n"
                         f"against\n{schema}")
    writer.write_table(table)


def _dictionary_columns(schema: Any) -> list[str]:
    """The columns of ``schema`` that Parquet writes with dictionary encoding: the integer
    and flag columns, whose few distinct values a dictionary holds cheaply. Float columns
    are written plain: their values rarely repeat, so a dictionary costs 2 to 4 times the
    writing time, and in a run's row groups of 8192 rows it makes the files larger too
    (20.4 MB plain against 22.2 MB for the tables of a 60 s run)."""
    pa = _pyarrow()
    return [field.name for field in schema if not pa.types.is_floating(field.type)]


def import_writers(fmt: str = "csv") -> None:
    """Import what writing tables of format ``fmt`` needs (pyarrow takes 0.1 to 0.3 s to
    import: a run starts this in a thread of its own while it builds its model)."""
    _parquet() if fmt == "parquet" else _pyarrow()


def _csv_columns(columns: Mapping[str, Any]) -> tuple[list[str], list[np.ndarray], int]:
    """Validate the columns: names, 1-D arrays of one length, numeric or bool dtype."""
    if not columns:
        raise ValueError("write_csv: expected at least one column, got none")
    names: list[str] = []
    arrays: list[np.ndarray] = []
    nrows: int | None = None
    for name, values in columns.items():
        if not isinstance(name, str) or not name or _BAD_NAME.search(name) or name != name.strip():
            raise ValueError(
                f"write_csv: column name {name!r}: expected a non-empty string without "
                "commas, quotes, line breaks or surrounding spaces"
            )
        arr = np.asarray(values)
        if arr.ndim != 1:
            raise ValueError(
                f"write_csv: column {name!r}: expected a 1-D array, got shape {arr.shape}"
            )
        if arr.dtype.kind not in "biuf":
            raise TypeError(
                f"write_csv: column {name!r}: expected a bool, integer or float array, "
                f"got dtype {arr.dtype}"
            )
        if nrows is None:
            nrows = arr.shape[0]
        elif arr.shape[0] != nrows:
            raise ValueError(
                f"write_csv: column {name!r}: expected {nrows} rows like column "
                f"{names[0]!r}, got {arr.shape[0]}"
            )
        names.append(name)
        arrays.append(arr)
    return names, arrays, int(nrows or 0)


def arrow_table(columns: Mapping[str, Any]) -> Any:
    """The columns as a ``pyarrow.Table``: floats as float64, bools and signed integers as
    int64 (a flag is 0 or 1), unsigned integers as uint64.

    Raises
    ------
    ValueError, TypeError
        As :func:`write_csv`: no columns, a bad name, a non-1-D column, columns of
        different lengths, or a column that is not bool, integer or float.
    """
    names, arrays, _ = _csv_columns(columns)
    return _to_table(names, arrays)


def _to_table(names: list[str], arrays: list[np.ndarray]) -> Any:
    """Checked columns as a ``pyarrow.Table`` (types as :func:`arrow_table`), without copies."""
    pa = _pyarrow()
    types = {"f": (np.float64, pa.float64()), "u": (np.uint64, pa.uint64())}
    cols = []
    for arr in arrays:
        target, arrow_type = types.get(arr.dtype.kind, (np.int64, pa.int64()))
        data = np.ascontiguousarray(arr, dtype=target)
        # the array's memory as the column's buffer, without a null mask: no copy (and
        # pa.array's test for a numpy masked array would import numpy.ma, 12 ms)
        cols.append(pa.Array.from_buffers(arrow_type, len(data), [None, pa.py_buffer(data)]))
    return pa.Table.from_arrays(cols, names=names)


def _csv_header(table: Any) -> bytes:
    """The header line of ``table``'s CSV (UTF-8)."""
    return (",".join(table.column_names) + "\n").encode("utf-8")


def _write_csv_rows(table: Any, file: Any) -> None:
    """The rows of ``table`` as CSV text (UTF-8, ``\\n`` line ends) to ``file`` (a pyarrow
    native file), formatted by pyarrow's CSV writer with the GIL released: floats in the
    shortest form that reads back as the same double, integers as integers. A column whose
    cells all hold the same bits is formatted once (:func:`_constant_as_text`)."""
    pa = _pyarrow()
    if table.num_rows:
        pa.csv.write_csv(_constant_as_text(table), file, pa.csv.WriteOptions(include_header=False, quoting_style="none"))


def _constant_as_text(table: Any) -> Any:
    """``table`` with each column whose cells all hold the same bits (a force that stays
    zero, a normal force on a flat road, a flag) replaced by its first cell's text as
    pyarrow's CSV writer formats it, repeated: the same CSV bytes for a fraction of the
    formatting (written unquoted: a number's text holds no comma or quote)."""
    pa = _pyarrow()
    same = []
    for k, column in enumerate(table.columns):
        if column.num_chunks != 1:
            continue
        values = column.chunk(0).to_numpy(zero_copy_only=True)
        bits = values.view(np.uint64) if values.dtype.itemsize == 8 else values
        if bits[0] == bits[-1] and (bits == bits[0]).all():
            same.append(k)
    if not same:
        return table
    first = pa.BufferOutputStream()
    pa.csv.write_csv(table.select(same).slice(0, 1), first, pa.csv.WriteOptions(include_header=False))
    texts = first.getvalue().to_pybytes().decode("utf-8").rstrip("\n").split(",")
    for k, text in zip(same, texts):
        table = table.set_column(k, table.field(k).name, pa.repeat(pa.scalar(text, pa.string()), table.num_rows))
    return table


def _csv_text(names: list[str], arrays: list[np.ndarray], spare: deque | None = None) -> Any:
    """The rows of a block as CSV text, as :func:`_write_csv_rows` writes them: (the
    buffer it is in, its length), or None for no rows. The buffer holds the longest text
    the block can have (it never grows by copies); one of ``spare`` (buffers given back
    after their text was written) is taken if one is large enough, so that a stream's
    blocks reuse memory whose pages are already mapped."""
    table = _to_table(names, arrays)
    if not table.num_rows:
        return None
    pa = _pyarrow()
    need = table.num_rows * (table.num_columns * CELL_BYTES + 1)
    buf = None
    while spare:
        try:
            candidate = spare.popleft()
        except IndexError:  # (another thread took the last one)
            break
        if candidate.size >= need:
            buf = candidate
            break
    if buf is None:
        buf = pa.allocate_buffer(need)
    sink = pa.FixedSizeBufferWriter(buf)
    try:
        _write_csv_rows(table, sink)
    except OSError:  # (longer text than CELL_BYTES allows: a buffer that grows instead)
        grown = pa.BufferOutputStream()
        _write_csv_rows(table, grown)
        text = grown.getvalue()
        return text, text.size
    return buf, sink.tell()


CELL_BYTES = 26
"""The most bytes a cell and its separator take in the CSV text: 25 for the longest
double (``-0.0000012345678901234567``: pyarrow writes a number from 1e-6 on without an
exponent), 20 for an int64 (``-9223372036854775808``). A block whose text would not fit
(it cannot happen with these formats) is formatted into a buffer that grows."""

FORMAT_THREADS = 2
"""Threads that format the CSV blocks of the streams writing in the background (shared by
all the streams of the process; pyarrow formats with the GIL released). A 60 s run's two
tables are 2.8 million doubles of text: in one thread the formatting of the larger one
alone outlasts the run."""

_FORMAT_POOL: list = []
"""[the pool or None, the process it was made in]."""


def _formatters() -> Any:
    """The shared pool of :data:`FORMAT_THREADS` formatting threads (made on first use in
    each process: a forked child has none of its parent's threads), or None where one CPU
    is all there is (then each stream formats in its own thread)."""
    if _FORMAT_POOL and _FORMAT_POOL[1] != os.getpid():
        _FORMAT_POOL.clear()
    if not _FORMAT_POOL:
        try:
            cpus = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):  # pragma: no cover - not on Linux
            cpus = os.cpu_count() or 1
        pool = None
        if cpus >= 2:
            from concurrent.futures import ThreadPoolExecutor

            pool = ThreadPoolExecutor(max_workers=FORMAT_THREADS, thread_name_prefix="format-csv")
        _FORMAT_POOL[:] = [pool, os.getpid()]
    return _FORMAT_POOL[0]


ADDRESS_SPACE_FOR_THREADS = 4 * 2**30
"""Below this limit of the address space (``ulimit -v``) tables are written without
threads of their own: each thread that allocates reserves a 64 MB arena of address space
in glibc (and pyarrow itself about 200 MB), and under ``ulimit -v 600000`` a run with these
threads aborts in pyarrow's allocator."""


def threads_allowed() -> bool:
    """Whether the tables may be written by threads of their own: not when the address
    space of the process is limited below :data:`ADDRESS_SPACE_FOR_THREADS`."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):  # pragma: no cover - no such limit here
        return True
    return soft == resource.RLIM_INFINITY or soft >= ADDRESS_SPACE_FOR_THREADS


def _write_all(fd: int, data: Any) -> None:
    """Write every byte of ``data`` (a buffer) to ``fd`` (``os.write`` may write part)."""
    view = memoryview(data).cast("B")
    while view:
        n = os.write(fd, view)
        view = view[n:]


class TableStream:
    """A table written in blocks of rows, for runs too long to hold in memory: a CSV file
    (:class:`CsvStream`) or a Parquet file (:class:`ParquetStream`).

    Rows go to a hidden temporary file beside the target (``.NAME.XXXX.tmp``);
    :meth:`close` makes it durable and renames it onto the target, so a reader never sees
    half a file, and :meth:`discard` removes it. The columns come from the first block;
    later blocks must have the same ones.

    With ``background``, the blocks are converted and written by one thread of their own,
    in order, while the caller goes on (pyarrow releases the GIL): :meth:`append` returns
    at once unless :data:`MAX_PENDING_BLOCKS` blocks are already waiting. After each block
    a third thread starts an fsync of what is written so far, so that the disk keeps up
    with the run and :meth:`close` has only the last rows to make durable. A write or
    fsync that fails (a full disk) is raised by a later :meth:`append` or by
    :meth:`close`, as an :class:`gaussopt.output.atomic.OutputError` naming the file.

    Parameters
    ----------
    path : str or os.PathLike
        The final file name; its directory must exist.
    background : bool, optional
        Write in a thread of the stream's own (unless :func:`threads_allowed` says no).
    """

    suffix = ""

    def __init__(self, path: str | os.PathLike[str], background: bool = False):
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        except OSError as err:
            raise write_error(self.path, err) from err
        self._tmp = Path(tmp)
        self._fd: int | None = fd
        self._names: list[str] | None = None
        self._pending: deque = deque()
        self._pool = None
        self._sealing = False
        self._syncer = None
        self._syncing = None
        if background and threads_allowed():
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"write-{self.path.name}")
        self.rows = 0
        """Rows appended so far."""
        self.bytes_written = 0
        """Bytes in the file so far (the Parquet footer is added by :meth:`close`)."""
        self.closed = False

    # -- what a format does
    def _write_block(self, table: Any) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _finish_file(self) -> None:
        """Whatever the format writes at the end (before the file is made durable)."""

    def _release(self) -> None:
        """Close what the format holds open (after a failure too)."""

    # -- the stream
    def _failure(self, err: OSError) -> OutputError:
        return write_error(self.path, err)

    def _wait(self, future) -> None:
        try:
            future.result()
        except OutputError:
            raise
        except OSError as err:
            raise self._failure(err) from None

    def append(self, columns: Mapping[str, Any]) -> None:
        """Add a block of rows (the columns of :func:`write_csv`).

        Raises
        ------
        OutputError
            If this or an earlier block could not be written (then the stream should be
            discarded).
        ValueError, TypeError
            On bad columns, or columns other than the first block's.
        """
        if self.closed or self._fd is None or self._sealing:
            raise RuntimeError(f"{type(self).__name__} {self.path}: append after close")
        names, arrays, nrows = _csv_columns(columns)
        if self._names is None:
            self._names = names
        elif names != self._names:
            raise ValueError(f"{type(self).__name__} {self.path}: a block with other columns ({', '.join(names)})")
        if self._pool is None:
            try:
                self._write_block(_to_table(names, arrays))
            except OSError as err:
                raise self._failure(err) from None
        else:  # the conversion too happens in the stream's thread (numpy copies and pyarrow release the GIL)
            while self._pending and self._pending[0].done():
                self._wait(self._pending.popleft())
            self._pending.append(self._submit(names, arrays))
            while len(self._pending) > MAX_PENDING_BLOCKS:
                self._wait(self._pending.popleft())
        self.rows += nrows

    def _submit(self, names: list[str], arrays: list[np.ndarray]) -> Any:
        """Hand a block to the stream's thread; return the future of its writing."""
        return self._pool.submit(self._convert_and_write, names, arrays)

    def _convert_and_write(self, names: list[str], arrays: list[np.ndarray]) -> None:
        self._write_block(_to_table(names, arrays))
        self._sync_soon()

    def _sync_soon(self) -> None:
        """Start making the rows written so far durable (an fsync in a thread of its own,
        unless one is still running), so that the fsync of :meth:`_seal` finds little left
        to do: the disk works while the run computes, not after it. A failed fsync is
        kept for :meth:`_synced` to raise."""
        if self._syncing is None or self._syncing.done() and self._syncing.exception() is None:
            if self._syncer is None:
                from concurrent.futures import ThreadPoolExecutor

                self._syncer = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"sync-{self.path.name}")
            self._syncing = self._syncer.submit(os.fsync, self._fd)

    def _synced(self) -> None:
        """Wait for the fsync that :meth:`_sync_soon` started (its failure is raised)."""
        syncing, self._syncing = self._syncing, None
        if syncing is not None:
            syncing.result()

    def _drain(self) -> None:
        while self._pending:
            self._wait(self._pending.popleft())

    def _seal(self) -> None:
        """End the file and make it durable (fsync)."""
        self._finish_file()
        self._release()
        self._synced()
        os.fsync(self._fd)

    def seal_soon(self) -> None:
        """Let the stream's thread end the file and make it durable (fsync) after the
        blocks still being written, while the caller goes on (other streams' files can be
        made durable at the same time); :meth:`close` waits for it. No block may be
        appended after this. Without a thread of its own, :meth:`close` does it all."""
        if self._pool is not None and not self.closed and not self._sealing:
            self._sealing = True
            self._pending.append(self._pool.submit(self._seal))

    def close(self) -> Path:
        """Wait for the blocks still being written, make the file durable (fsync) and
        rename it onto :attr:`path`. A failure discards the temporary file and raises
        :class:`OutputError`. Closing twice is harmless."""
        if self.closed:
            return self.path
        try:
            self._drain()
            if not self._sealing:
                self._seal()
            os.close(self._fd)
            self._fd = None
            os.chmod(self._tmp, 0o666 & ~process_umask())
            os.replace(self._tmp, self.path)
        except OSError as err:
            failure = err if isinstance(err, OutputError) else self._failure(err)
            self.discard()
            raise failure from None
        except BaseException:
            self.discard()
            raise
        self.closed = True
        self._shutdown()
        return self.path

    def discard(self) -> None:
        """Stop writing and remove the temporary file (the target is left as it was)."""
        for future in self._pending:
            future.cancel()
        for future in self._pending:
            with contextlib.suppress(BaseException):
                future.result()
        self._pending.clear()
        with contextlib.suppress(BaseException):
            self._synced()
        with contextlib.suppress(Exception):
            self._release()
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None
        self._tmp.unlink(missing_ok=True)
        self.closed = True
        self._shutdown()

    def _shutdown(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        if self._syncer is not None:
            self._syncer.shutdown(wait=True)
            self._syncer = None


class CsvStream(TableStream):
    """A CSV table written in blocks (:class:`TableStream`), in :func:`write_csv`'s format:
    the header comes from the first block. The rows are formatted by pyarrow's CSV writer
    (no GIL): in the background by the shared formatting threads (:func:`_formatters`),
    each block into a buffer sized for the longest text it can have (it never grows by
    copies), then written to the temporary file in order by the stream's thread; else
    straight into the temporary file through a native file of pyarrow's own."""

    suffix = ".csv"

    def __init__(self, path: str | os.PathLike[str], background: bool = False):
        super().__init__(path, background)
        self._file = None
        self._spare: deque = deque()  # buffers whose text is written (see _csv_text)

    def _write_block(self, table: Any) -> None:
        pa = _pyarrow()
        if self._file is None:
            self._file = pa.OSFile(str(self._tmp), "wb")
            self._file.write(_csv_header(table))
        _write_csv_rows(table, self._file)
        self.bytes_written = self._file.tell()

    def _submit(self, names: list[str], arrays: list[np.ndarray]) -> Any:
        """Format the block in the shared pool (:func:`_formatters`: blocks of this and
        other streams are formatted side by side) and write its text in the stream's
        thread, in order: the next block's formatting needs no wait for this one's."""
        pool = _formatters()
        if pool is None:
            return super()._submit(names, arrays)
        text = pool.submit(_csv_text, names, arrays, self._spare)
        return self._pool.submit(self._write_text, names, text)

    def _write_text(self, names: list[str], text: Any) -> None:
        done = text.result()
        pa = _pyarrow()
        if self._file is None:
            self._file = pa.OSFile(str(self._tmp), "wb")
            self._file.write((",".join(names) + "\n").encode("utf-8"))
        if done is not None:
            buf, n = done
            self._file.write(buf.slice(0, n))
            self._spare.append(buf)
        self.bytes_written = self._file.tell()
        self._sync_soon()

    def _finish_file(self) -> None:
        if self._file is None and self._names is not None:  # (a stream of empty blocks)
            _write_all(self._fd, (",".join(self._names) + "\n").encode("utf-8"))
        self._release()

    def _release(self) -> None:
        file, self._file = self._file, None
        self._spare.clear()
        if file is not None:
            file.close()


class ParquetStream(TableStream):
    """A Parquet table written in blocks (:class:`TableStream`): one row group per block,
    columns compressed with :data:`PARQUET_COMPRESSION`; the schema comes from the first
    block."""

    suffix = ".parquet"

    def __init__(self, path: str | os.PathLike[str], background: bool = False):
        super().__init__(path, background)
        self._writer = None

    def _open(self, schema: Any) -> None:
        # pyarrow writes the temporary file through a native file of its own (no GIL);
        # the stream's descriptor stays open on the same file for the fsync
        self._writer = _parquet_writer(self._tmp, schema)
        self._schema = schema

    def _write_block(self, table: Any) -> None:
        if self._writer is None:
            self._open(table.schema)
        _write_parquet_block(self._writer, self._schema, table)
        self.bytes_written = os.fstat(self._fd).st_size

    def _finish_file(self) -> None:
        if self._writer is None:  # no block: an empty table with no columns
            self._open(_pyarrow().schema([]))
        writer, self._writer = self._writer, None
        writer.close()
        self.bytes_written = os.fstat(self._fd).st_size

    def _release(self) -> None:
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()


def table_stream(folder: str | os.PathLike[str], name: str, fmt: str = "csv",
                 background: bool = False) -> TableStream:
    """The stream of table ``name`` in ``folder``: ``NAME.csv`` or ``NAME.parquet``.

    Parameters
    ----------
    fmt : str
        One of :data:`TABLE_FORMATS`.
    """
    if fmt not in TABLE_FORMATS:
        raise ValueError(f"table format: expected one of {', '.join(TABLE_FORMATS)}, got {fmt!r}")
    cls = ParquetStream if fmt == "parquet" else CsvStream
    return cls(Path(folder) / f"{name}.{fmt}", background=background)


def write_csv(path: str | os.PathLike[str], columns: Mapping[str, Any]) -> Path:
    """Write a table of columns to a CSV file, atomically, at full double precision.

    The first line is the header: the column names in the mapping's order, separated by
    commas. Then one line per row, written by pyarrow's CSV writer: float cells in the
    shortest decimal form that reads back as the same double (``float(cell)`` gives the
    value bit for bit: ``0.1``, ``12``, ``0.30000000000000004``, ``1e-7``, ``-0``; NaN and
    infinities as ``nan``, ``inf``, ``-inf``); bool and integer columns as integers
    (``0``/``1`` for bools).

    Parameters
    ----------
    path : str or os.PathLike
        Output file; its directory is created if missing.
    columns : Mapping[str, array_like]
        Column name -> values, each 1-D of the same length ``(nrows,)``. Names must not
        contain commas, quotes or line breaks. Dtypes: bool, integer or float.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        On an empty mapping, a bad name, a non-1-D column or columns of different lengths.
    TypeError
        On a column that is not bool, integer or float.
    """
    table = arrow_table(columns)
    pa = _pyarrow()
    with atomic_path(path) as tmp, pa.OSFile(str(tmp), "wb") as file:
        file.write(_csv_header(table))
        _write_csv_rows(table, file)
    return Path(path)


def write_parquet(path: str | os.PathLike[str], columns: Mapping[str, Any]) -> Path:
    """Write a table of columns to a Parquet file, atomically (the columns and their
    checks as :func:`write_csv`; types as :func:`arrow_table`).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    table = arrow_table(columns)
    with atomic_path(path) as tmp:
        writer = _parquet_writer(tmp, table.schema)
        try:
            writer.write_table(table)
        finally:
            writer.close()
    return Path(path)


def _typed_columns(path: Path, names: list[str], dtypes: Mapping[str, Any]) -> dict[str, np.dtype]:
    """The dtype each column is read as (float64 unless ``dtypes`` says otherwise), the names checked."""
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: expected distinct column names, got {names!r}")
    unknown = sorted(set(dtypes) - set(names))
    if unknown:
        raise KeyError(f"{path}: dtypes given for columns not in the file: {unknown!r}")
    return {name: np.dtype(dtypes.get(name, np.float64)) for name in names}


def _to_numpy(column: Any, want: np.dtype) -> np.ndarray:
    """A pyarrow column as a contiguous array of dtype ``want`` (a bool: ``!= 0``)."""
    values = np.ascontiguousarray(column.to_numpy(zero_copy_only=False))
    if want.kind == "b":
        return values != 0
    return values.astype(want, copy=False)


def read_csv(
    path: str | os.PathLike[str],
    dtypes: Mapping[str, Any] | None = None,
) -> dict[str, np.ndarray]:
    """Read a CSV file written by :func:`write_csv` (or any CSV of numbers with a header).

    Every column is returned as ``float64`` (which holds the written floats exactly, and
    integers exactly up to 2**53) unless ``dtypes`` names another dtype for it: columns
    given an integer dtype are parsed as integers (exact at any size), a bool dtype gives
    ``cell != 0``. The cells are parsed by pyarrow's CSV reader (correctly rounded, so a
    17-digit or shortest-form cell gives back its double exactly).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file: a header line of column names, then rows of numbers.
    dtypes : Mapping[str, dtype-like], optional
        Column name -> dtype for columns that should not be float64, e.g.
        ``{"stuck1": bool, "stuck2": bool}``. Names not in the file raise ``KeyError``.

    Returns
    -------
    dict[str, numpy.ndarray]
        Column name -> 1-D array of shape ``(nrows,)``, in the file's column order.

    Raises
    ------
    ValueError
        If the file is empty, has duplicate column names, or a row with the wrong number of
        cells or a cell that is not a number.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        header = fh.readline().decode("utf-8-sig", errors="replace")  # a byte-order mark is not a name
    if not header.strip():
        raise ValueError(f"{path}: expected a header line of column names, got an empty file")
    names = [name.strip() for name in header.rstrip("\r\n").split(",")]
    wanted = _typed_columns(path, names, dict(dtypes or {}))
    pa = _pyarrow()
    types = {}
    for name, dt in wanted.items():
        types[name] = pa.uint64() if dt.kind == "u" else pa.int64() if dt.kind in "bi" else pa.float64()
    try:
        table = pa.csv.read_csv(
            path,
            read_options=pa.csv.ReadOptions(column_names=names, skip_rows=1),
            convert_options=pa.csv.ConvertOptions(
                column_types=types, null_values=[], strings_can_be_null=False,
                quoted_strings_can_be_null=False,
            ),
        )
    except pa.ArrowInvalid as err:
        raise ValueError(f"{path}: {' '.join(str(err).split())}") from None
    return {name: _to_numpy(table.column(k), wanted[name]) for k, name in enumerate(names)}


def read_parquet(
    path: str | os.PathLike[str],
    dtypes: Mapping[str, Any] | None = None,
) -> dict[str, np.ndarray]:
    """Read a Parquet file written by :func:`write_parquet` or a :class:`ParquetStream`,
    as :func:`read_csv` reads a CSV file: every column as ``float64`` unless ``dtypes``
    names another dtype for it.

    Raises
    ------
    ValueError
        If the file is not a Parquet file of numeric columns.
    """
    path = Path(path)
    pa = _parquet()
    try:
        table = pa.parquet.read_table(path)
    except pa.ArrowException as err:
        raise ValueError(f"{path}: {' '.join(str(err).split())}") from None
    names = list(table.column_names)
    wanted = _typed_columns(path, names, dict(dtypes or {}))
    out = {}
    for k, name in enumerate(names):
        column = table.column(k)
        if not (pa.types.is_integer(column.type) or pa.types.is_floating(column.type)
                or pa.types.is_boolean(column.type)):
            raise ValueError(f"{path}: column {name!r}: expected numbers, got {column.type}")
        out[name] = _to_numpy(column, wanted[name])
    return out


def read_table_file(
    path: str | os.PathLike[str],
    dtypes: Mapping[str, Any] | None = None,
) -> dict[str, np.ndarray]:
    """Read a table file by its extension: ``.parquet`` (:func:`read_parquet`), else CSV
    (:func:`read_csv`)."""
    if Path(path).suffix.lower() == ".parquet":
        return read_parquet(path, dtypes)
    return read_csv(path, dtypes)


def table_path(folder: str | os.PathLike[str], name: str) -> Path | None:
    """The file of table ``name`` in ``folder``: ``NAME.parquet`` or ``NAME.csv``, the newer
    if both are there (a run writes one and removes the other); None if neither is."""
    found = [p for p in (Path(folder) / f"{name}.parquet", Path(folder) / f"{name}.csv") if p.is_file()]
    if not found:
        return None
    return max(found, key=lambda p: p.stat().st_mtime_ns)


def read_table(
    folder: str | os.PathLike[str],
    name: str,
    dtypes: Mapping[str, Any] | None = None,
) -> dict[str, np.ndarray]:
    """Read table ``name`` (``trajectory``, ``reactions``, ...) of a folder, in whichever
    format it was written (:func:`table_path`).

    Raises
    ------
    FileNotFoundError
        If the folder has neither ``NAME.parquet`` nor ``NAME.csv``.
    ValueError
        As :func:`read_csv` and :func:`read_parquet`.
    """
    path = table_path(folder, name)
    if path is None:
        raise FileNotFoundError(f"{Path(folder) / (name + '.csv')}: no such file (nor {name}.parquet)")
    return read_table_file(path, dtypes)


def table_column_names(path: Path) -> list[str]:
    """The column names of a table file (CSV header or Parquet schema)."""
    if path.suffix.lower() == ".parquet":
        import_writers("parquet")
        import pyarrow.parquet as pq

        return list(pq.read_schema(path).names)
    with open(path, "rb") as fh:
        return [n.strip() for n in fh.readline().decode("utf-8", errors="replace").rstrip("\r\n").split(",")]


def table_blocks(path: Path, columns: Sequence[str], rows: int = 65536,
                 csv_block_bytes: int = 1 << 20) -> Iterator[dict[str, np.ndarray]]:
    """The named columns of a table file in blocks (``rows`` rows of a Parquet file, a
``csv_block_bytes`` of CSV text), as float64.

    Raises
    ------
    ValueError
        A cell that is not a number (the message names the file)."""
    import_writers("parquet" if path.suffix.lower() == ".parquet" else "csv")
    import pyarrow as pa

    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        # one row group at a time, on this thread: pre-buffering and threads read ahead
        batches = pq.ParquetFile(path, pre_buffer=False).iter_batches(batch_size=rows, columns=list(columns),
                                                                      use_threads=False)
    else:
        import pyarrow.csv as pcsv

        batches = pcsv.open_csv(
            path, read_options=pcsv.ReadOptions(block_size=csv_block_bytes, use_threads=False),
            convert_options=pcsv.ConvertOptions(include_columns=list(columns),
                                                column_types={c: pa.float64() for c in columns}))
    try:
        for batch in batches:
            yield {c: batch.column(c).to_numpy(zero_copy_only=False).astype(float, copy=False) for c in columns}
    except pa.ArrowInvalid as err:
        raise ValueError(f"{path}: {' '.join(str(err).split())}") from None
