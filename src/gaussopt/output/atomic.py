"""Files written whole or not at all, and the folders they go into.

Every file is first written to a temporary file in the same directory as the target and
then moved over it with :func:`os.replace`, which is atomic on POSIX and Windows when both
names are on the same file system. A reader therefore sees either the old file or the
complete new one, never half a file; if writing fails, the old file is left untouched and
the temporary file is removed. A failure is an :class:`OutputError` of one line that names
the file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

__all__ = [
    "OutputError",
    "atomic_path",
    "atomic_write",
    "format_bytes",
    "prepare_output_dir",
    "process_umask",
    "write_error",
]

_UMASK_LOCK = threading.Lock()


class OutputError(OSError):
    """An output folder or file cannot be written: the message names it and says why, on
    one line. ``path`` is the file (or folder), ``cause_errno`` the errno of the failure
    (``errno.ENOSPC`` for a full disk), when known."""

    path: Path | None = None
    cause_errno: int | None = None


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


def write_error(target: Path, err: OSError) -> OutputError:
    """The one-line error of a file that could not be written (a full disk, ...).

    Parameters
    ----------
    target : pathlib.Path
        The file.
    err : OSError
        The failure.

    Returns
    -------
    OutputError
        ``"<target>: cannot write it (<the system's words for the errno>)"``, with
        ``path`` and ``cause_errno`` set.
    """
    # (the system's words for its errno: pyarrow's native files add their own around them)
    reason = os.strerror(err.errno) if isinstance(err.errno, int) and err.errno > 0 else None
    out = OutputError(f"{target}: cannot write it ({reason or err.strerror or err or type(err).__name__})")
    out.path = target
    out.cause_errno = err.errno
    return out


def format_bytes(n: float) -> str:
    """A size in decimal units, 3 significant digits.

    Parameters
    ----------
    n : float
        The size [B].

    Returns
    -------
    str
        ``512 B``, ``4.61 MB``, ``98.4 GB``, ...
    """
    n = float(n)
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if abs(n) < 999.5 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1000.0
    return f"{n:.3g} PB"  # pragma: no cover


def process_umask() -> int:
    """The process umask (read by setting and restoring it, under a lock).

    Returns
    -------
    int
        The permission bits a new file does not get (``0o022`` typically).
    """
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
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(
            dir=target.parent, prefix=f".{target.name}.", suffix=f".tmp{target.suffix}"
        )
        os.close(fd)
    except OSError as err:
        raise write_error(target, err) from err
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~process_umask())
        with open(tmp, "rb+") as fh:  # make the content durable before it becomes visible
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except OSError as err:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        if isinstance(err, OutputError):
            raise
        raise write_error(target, err) from err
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
