"""Output files, written atomically: CSV tables, JSON documents and figures.

Every file is first written to a temporary file in the same directory as the target and
then moved over it with :func:`os.replace`, which is atomic on POSIX and Windows when both
names are on the same file system. A reader therefore sees either the old file or the
complete new one, never half a file; if writing fails, the old file is left untouched and
the temporary file is removed.

This module does not import matplotlib: :func:`save_figure` only calls ``fig.savefig``.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import re
import tempfile
import threading
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "OutputError",
    "atomic_path",
    "atomic_write",
    "read_csv",
    "save_figure",
    "write_csv",
    "write_json",
    "prepare_output_dir",
]

FLOAT_FORMAT = "%.17g"
"""printf format of float cells: 17 significant digits, enough to round-trip any double
exactly (``float(text) == value`` bit for bit)."""

_UMASK_LOCK = threading.Lock()


class OutputError(OSError):
    """An output folder or file cannot be written: the message names it and says why, on
    one line."""


def prepare_output_dir(path: str | os.PathLike[str]) -> Path:
    """Make sure ``path`` can take a command's outputs, before any work is done: create it
    (with its parents) if needed, and check that it is a folder that a file can be written
    into (a probe file is created and removed).

    Raises
    ------
    OutputError
        One line naming the folder: a file in the way, a parent that is a file, no
        permission, a read-only file system, no such place (``/proc/...``), ...
    """
    target = Path(path)
    if target.exists() and not target.is_dir():
        raise OutputError(f"{target}: expected a folder to write the outputs into, got an existing file")
    try:
        target.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=target, prefix=".write-probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        reason = err.strerror or type(err).__name__
        if isinstance(err, (NotADirectoryError, FileExistsError)):
            reason = "a part of the path is an existing file"
        raise OutputError(f"{target}: cannot write the outputs there ({reason})") from None
    return target


def _umask() -> int:
    """The process umask (read by setting and restoring it, under a lock)."""
    with _UMASK_LOCK:
        mask = os.umask(0)
        os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success move it over ``path``.

    The temporary file lives in the target's directory (created if missing), is hidden
    (its name starts with ``.``) and keeps the target's extension, so that tools choosing a
    format by extension (``savefig``) pick the right one. When the ``with`` block exits
    normally the temporary file is flushed to disk and renamed onto ``path`` with
    :func:`os.replace`; when it raises, the temporary file is deleted, ``path`` is left as
    it was and the exception propagates.

    The new file gets the permissions of an ordinary new file (``0o666`` minus the umask)
    rather than the private mode of :func:`tempfile.mkstemp`.

    Parameters
    ----------
    path : str or os.PathLike
        The final file name.

    Yields
    ------
    pathlib.Path
        The temporary file (already created, empty) to write to.
    """
    target = Path(path)
    if target.name in ("", ".", ".."):
        raise ValueError(f"{path}: expected a file name, got a directory-like path")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        dir=target.parent, prefix=f".{target.name}.", suffix=f".tmp{target.suffix}"
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        with open(tmp, "rb+") as fh:  # make the content durable before it becomes visible
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def atomic_write(
    path: str | os.PathLike[str],
    writer_fn: Callable[[IO[Any]], Any],
    *,
    binary: bool = False,
) -> Path:
    """Write a file atomically through ``writer_fn``.

    Parameters
    ----------
    path : str or os.PathLike
        The final file name; its directory is created if missing.
    writer_fn : callable
        Called once with an open file object (text, UTF-8, ``"\\n"`` line endings; or
        binary if ``binary``) and writes the whole content. If it raises, nothing is
        replaced and the exception propagates.
    binary : bool, optional
        Open the temporary file in binary mode.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    target = Path(path)
    with atomic_path(target) as tmp:
        if binary:
            with open(tmp, "wb") as fh:
                writer_fn(fh)
        else:
            with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
                writer_fn(fh)
    return target


# ---- CSV ----------------------------------------------------------------------------

_BAD_NAME = re.compile(r'[,"\r\n]')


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


def _format_rows(columns: Mapping[str, Any]) -> tuple[str, str, int]:
    """(header line, the rows as text, row count). Floats are written with ``%.17g`` (they
    read back as the same double), bool and integer columns as integers."""
    names, arrays, nrows = _csv_columns(columns)
    cells = []
    for arr in arrays:
        if arr.dtype.kind == "f":
            cells.append(list(map(format, arr.astype(np.float64).tolist(), itertools.repeat(".17g"))))
        else:
            cells.append(list(map(str, arr.astype(np.int64 if arr.dtype.kind != "u" else np.uint64).tolist())))
    body = "".join(",".join(row) + "\n" for row in zip(*cells)) if nrows else ""
    return ",".join(names) + "\n", body, nrows


class CsvStream:
    """A CSV file written in blocks of rows, for runs too long to hold in memory.

    Rows go to a hidden temporary file beside the target; :meth:`close` renames it onto the
    target (so a reader never sees half a file) and :meth:`discard` removes it. The format
    is :func:`write_csv`'s; the header comes from the first block, and later blocks must
    have the same columns.
    """

    def __init__(self, path: str | os.PathLike[str]):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        self._tmp = Path(tmp)
        self._fh: IO[str] | None = os.fdopen(fd, "w", encoding="utf-8", newline="\n")
        self._header: str | None = None
        self.rows = 0

    def append(self, columns: Mapping[str, Any]) -> None:
        header, body, nrows = _format_rows(columns)
        if self._fh is None:
            raise RuntimeError(f"CsvStream {self.path}: append after close")
        if self._header is None:
            self._header = header
            self._fh.write(header)
        elif header != self._header:
            raise ValueError(f"CsvStream {self.path}: a block with other columns ({header.strip()})")
        self._fh.write(body)
        self.rows += nrows

    def close(self) -> Path:
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None
            os.chmod(self._tmp, 0o666 & ~_umask())
            os.replace(self._tmp, self.path)
        return self.path

    def discard(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        self._tmp.unlink(missing_ok=True)


def write_csv(path: str | os.PathLike[str], columns: Mapping[str, Any]) -> Path:
    """Write a table of columns to a CSV file, atomically, at full double precision.

    The first line is the header: the column names in the mapping's order, separated by
    commas. Then one line per row. Float cells are written with ``%.17g`` (so
    ``float(cell)`` gives back the same double bit for bit; NaN and infinities as ``nan``,
    ``inf``, ``-inf``); bool and integer columns are written as integers (``0``/``1`` for
    bools).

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
    header, body, nrows = _format_rows(columns)

    def _write(fh: IO[str]) -> None:
        fh.write(header)
        fh.write(body)

    return atomic_write(path, _write)


def read_csv(
    path: str | os.PathLike[str],
    dtypes: Mapping[str, Any] | None = None,
) -> dict[str, np.ndarray]:
    """Read a CSV file written by :func:`write_csv`.

    Every column is returned as ``float64`` (which holds the written floats exactly, and
    integers exactly up to 2**53) unless ``dtypes`` names another dtype for it: columns
    given an integer dtype are parsed as integers (exact at any size), a bool dtype gives
    ``cell != 0``.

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
    dtypes = dict(dtypes or {})
    with open(path, encoding="utf-8", newline="") as fh:
        header = fh.readline()
        if not header.strip():
            raise ValueError(f"{path}: expected a header line of column names, got an empty file")
        names = [name.strip() for name in header.rstrip("\r\n").split(",")]
        if len(set(names)) != len(names):
            raise ValueError(f"{path}: expected distinct column names, got {names!r}")
        unknown = sorted(set(dtypes) - set(names))
        if unknown:
            raise KeyError(f"{path}: dtypes given for columns not in the file: {unknown!r}")
        wanted = {name: np.dtype(dtypes.get(name, np.float64)) for name in names}
        fields: list[tuple[str, Any]] = []
        for k, name in enumerate(names):
            kind = wanted[name].kind
            parse = np.uint64 if kind == "u" else np.int64 if kind in "bi" else np.float64
            fields.append((f"f{k}", parse))
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*[Ee]mpty input.*")
            warnings.filterwarnings("ignore", message=".*no data.*")
            try:
                table = np.loadtxt(fh, delimiter=",", dtype=fields, ndmin=1)
            except ValueError as err:
                raise ValueError(f"{path}: {err}") from None
    out: dict[str, np.ndarray] = {}
    for k, name in enumerate(names):
        col = np.ascontiguousarray(table[f"f{k}"])
        if wanted[name].kind == "b":
            col = col != 0
        else:
            col = col.astype(wanted[name], copy=False)
        out[name] = col
    return out


# ---- JSON ---------------------------------------------------------------------------


def _jsonable(obj: Any, where: str) -> Any:
    """A copy of ``obj`` made of JSON types: numpy scalars and arrays become Python
    numbers and lists, tuples become lists, paths strings, and NaN/inf become None."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.generic):
        if obj.dtype.kind == "c":
            raise TypeError(f"write_json: {where}: complex numbers have no JSON form")
        return _jsonable(obj.item(), where)
    if isinstance(obj, np.ndarray):
        kind = obj.dtype.kind
        if kind == "c":
            raise TypeError(f"write_json: {where}: complex arrays have no JSON form")
        if kind == "f" and not np.all(np.isfinite(obj)):
            boxed = obj.astype(object)
            boxed[~np.isfinite(obj)] = None
            return boxed.tolist()
        if kind in "biuf":
            return obj.tolist()
        return _jsonable(obj.tolist(), where)
    if isinstance(obj, Mapping):
        out: dict[Any, Any] = {}
        for key, value in obj.items():
            if isinstance(key, np.generic):
                key = key.item()
            if not isinstance(key, (str, int, float, bool)) and key is not None:
                raise TypeError(f"write_json: {where}: key {key!r} is not a str or number")
            out[key] = _jsonable(value, f"{where}[{key!r}]")
        return out
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v, f"{where}[{k}]") for k, v in enumerate(obj)]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"write_json: {where}: {type(obj).__name__} is not JSON serialisable")


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as a JSON document (indent 2, keys in insertion order), atomically.

    Numpy scalars and arrays are converted to Python numbers and (nested) lists, tuples to
    lists and paths to strings. Non-finite floats (NaN, inf, -inf), which JSON cannot
    represent, are written as ``null``. The file ends with a newline.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; its directory is created if missing.
    obj : Any
        A tree of dicts, lists, tuples, str, bool, None, numbers, numpy scalars/arrays.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    TypeError
        On a value with no JSON form (complex numbers, arbitrary objects), naming where in
        ``obj`` it is. Nothing is written then.
    """
    text = json.dumps(
        _jsonable(obj, "obj"), indent=2, sort_keys=False, allow_nan=False, ensure_ascii=False
    )
    return atomic_write(path, lambda fh: fh.write(text + "\n"))


# ---- figures ------------------------------------------------------------------------


def save_figure(fig: Any, path: str | os.PathLike[str], **savefig_kwargs: Any) -> Path:
    """Save a matplotlib figure atomically.

    The figure is saved to a temporary file with the same extension in the target's
    directory and then renamed over ``path``. The format is the extension of ``path``.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure (anything with a matplotlib-compatible ``savefig``).
    path : str or os.PathLike
        Output file, e.g. ``runs/seed_turn/path.png``; its directory is created if missing.
    **savefig_kwargs
        Passed to ``fig.savefig`` (e.g. ``dpi``); ``format`` is taken from ``path``.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    target = Path(path)
    fmt = target.suffix.lstrip(".").lower()
    if not fmt:
        raise ValueError(f"{path}: expected a file name with an extension (.png, .pdf, .svg)")
    with atomic_path(target) as tmp:
        fig.savefig(tmp, format=fmt, **savefig_kwargs)
    return target
